"""Render the reference jobs and list the sha256 of everything they wrote, to prove a change keeps datasets.

    python tools/reference_jobs.py render OUT_DIR      # the jobs, then OUT_DIR/hashes.txt
    python tools/reference_jobs.py compare A B         # the lines that differ between two hashes.txt

The jobs (small, a few seconds each on two cores): the demo's stills; a radtan lens with normals, radar and
LiDAR; a random flight with flow, an IMU and LiDAR; camera effects with the texture GSD; a twin of the first
job's shots (exported as poses.csv and rendered through --poses). Each job runs as ``python -m synthgen``, so
the synthgen that is imported decides (``PYTHONPATH=OTHER_CHECKOUT`` renders with another version; the jobs
run inside OUT_DIR, which holds no ``synthgen`` package). Listed: every member of every shard, the manifest,
the dataset card (README.md) and the recorded settings (``.synthgen/settings.json``, which decides whether an
old dataset resumes).
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"
SMALL = "--width 160 --height 120 --fx 150 --fy 150 --cx 79.5 --cy 59.5"
JOBS: dict[str, list[str]] = {
    name: args.split()
    for name, args in {
        "demo": "--n 6",
        "radtan_normal_radar_lidar": f"--n 4 {SMALL} --distortion-model radtan --distortion -0.2 0.05 0.001 -0.001 "
        "--outputs rgb,depth,normal --radar xwr18xx-aop --lidar vlp-16",
        "sequence_flow_imu_lidar": f"--trajectory random --sequences 2 --frames 4 --n 8 --rate 10 {SMALL} "
        "--outputs rgb,depth,flow --imu 200 --lidar vlp-16",
        "effects_gsd": f"--n 4 {SMALL} --camera-effects dji-mini-2 --texture-gsd",
    }.items()
}


def render(out: Path) -> None:
    """The jobs, run in ``out`` with paths relative to it (the mesh copied into ``out/mesh``): the manifests
    name the mesh and the twin's poses file as given, so two checkouts' folders compare byte for byte."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "mesh").mkdir(exist_ok=True)
    for f in DEMO.parent.glob(DEMO.stem + ".*"):
        shutil.copyfile(f, out / "mesh" / f.name)
    mesh = f"mesh/{DEMO.name}"

    def synthgen(*args: str) -> None:
        subprocess.run([sys.executable, "-m", "synthgen", *args, "--quiet"], check=True, cwd=out)

    for name, args in JOBS.items():
        synthgen("render", "--mesh", mesh, *args, "--out", name)
    synthgen("export", "demo", "--format", "folder", "--out", "demo_export")
    synthgen("render", "--mesh", mesh, "--poses", "demo_export/poses.csv", "--out", "twin")
    lines = []
    for name in [*JOBS, "twin"]:
        d = out / name
        for f in ("manifest.json", "README.md", ".synthgen/settings.json"):
            lines.append(f"{name}/{f} {hashlib.sha256((d / f).read_bytes()).hexdigest()}")
        for shard in sorted((d / "shards").glob("*.tar")):
            with tarfile.open(shard) as tar:
                for m in tar.getmembers():
                    data = tar.extractfile(m)
                    digest = hashlib.sha256(data.read() if data else b"").hexdigest()
                    lines.append(f"{name}/{shard.name}/{m.name} {digest}")
    (out / "hashes.txt").write_text("\n".join(lines) + "\n")
    print(f"{len(lines)} files hashed: {out / 'hashes.txt'}")


def compare(a: Path, b: Path) -> int:
    def read(p: Path) -> dict[str, str]:
        return dict(line.split() for line in (p / "hashes.txt").read_text().splitlines())

    A, B = read(a), read(b)
    differ = sorted(k for k in A.keys() | B.keys() if A.get(k) != B.get(k))
    for k in differ:
        print(f"{k}: {A.get(k, 'missing')[:12]} {B.get(k, 'missing')[:12]}")
    print(f"{len(A.keys() | B.keys()) - len(differ)} of {len(A.keys() | B.keys())} identical")
    return 1 if differ else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "render":
        render(Path(sys.argv[2]).resolve())
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(Path(sys.argv[2]), Path(sys.argv[3])))
    else:
        sys.exit(__doc__)
