"""The dataset contract: sample encoding, WebDataset shards, the manifest, and reading them back."""

from synthgen.dataset.reader import Dataset, Sample, open_dataset

__all__ = ["Dataset", "Sample", "open_dataset"]
