"""OBJ + MTL: which materials and textures a file references, and a copy Blender can import.

Photogrammetry OBJs arrive with dozens of materials, textures in sub-folders, Windows paths from
the machine that exported them, missing files, and UTM vertices. Blender 5.0's importer joins
``mtllib`` to the OBJ's folder even when it is absolute, shows a missing texture pink, and keeps
vertices in float32. So when anything needs fixing the host writes a copy into the cache: the
``v`` lines recentred in float64, one MTL with absolute texture paths, and every missing texture
or material replaced by a neutral grey (Kd 0.5).
"""

from __future__ import annotations

import mmap
import re
from dataclasses import dataclass
from pathlib import Path, PureWindowsPath

import numpy as np

from synthgen.files import atomic_write, publish, temp_name
from synthgen.mesh.cache import cache_dir

COPY_VERSION = 1  # bump when the copy's layout changes: old cached copies are then ignored
COPY_MTL = "synthgen.mtl"
GREY_KD = "Kd 0.5 0.5 0.5"
TEXTURE_KEYS = {
    "map_kd",
    "map_ka",
    "map_ks",
    "map_ke",
    "map_ns",
    "map_d",
    "map_bump",
    "bump",
    "disp",
    "decal",
    "norm",
    "refl",
    "map_pr",
    "map_pm",
    "map_ps",
}
# MTL texture options: (arguments always taken, most arguments); -o/-s/-t take one to three numbers.
OPTION_ARGS = {
    "-blendu": (1, 1),
    "-blendv": (1, 1),
    "-bm": (1, 1),
    "-boost": (1, 1),
    "-cc": (1, 1),
    "-clamp": (1, 1),
    "-imfchan": (1, 1),
    "-mm": (2, 2),
    "-texres": (1, 1),
    "-type": (1, 1),
    "-o": (1, 3),
    "-s": (1, 3),
    "-t": (1, 3),
}
_REFS = re.compile(rb"^[ \t]*(mtllib|usemtl)[ \t]+([^\r\n]*?)[ \t]*\r?$", re.M)


@dataclass(frozen=True)
class TextureRef:
    material: str
    key: str  # as written: map_Kd, map_Bump, ...
    options: str  # texture options before the file name, kept in the copy
    raw: str  # the file name as written in the MTL
    path: Path | None  # where the file was found; None: missing
    as_written: bool  # found exactly where the MTL says (no fix needed)


@dataclass(frozen=True)
class MtlLine:
    material: str | None
    text: str
    texture: TextureRef | None = None


@dataclass(frozen=True)
class MtlLibrary:
    name: str  # as written after mtllib
    path: Path | None  # None: missing
    as_written: bool  # Blender's importer finds it (relative to the OBJ's folder, as written)
    lines: tuple[MtlLine, ...] = ()

    @property
    def materials(self) -> list[str]:
        return list(dict.fromkeys(ln.material for ln in self.lines if ln.material is not None))


@dataclass(frozen=True)
class ObjMaterials:
    """Everything an OBJ references besides geometry, resolved on disk."""

    obj_path: Path
    libraries: tuple[MtlLibrary, ...]
    used: tuple[str, ...]  # usemtl names in order of first use

    @property
    def defined(self) -> set[str]:
        return {m for lib in self.libraries for m in lib.materials}

    @property
    def undefined(self) -> list[str]:
        return [m for m in self.used if m not in self.defined]

    @property
    def textures(self) -> list[TextureRef]:
        return [ln.texture for lib in self.libraries for ln in lib.lines if ln.texture is not None]

    @property
    def needs_fixing(self) -> bool:
        """Would Blender import the original differently from what synthgen promises?"""
        return (
            any(not lib.as_written for lib in self.libraries)
            or bool(self.undefined)
            or any(not t.as_written for t in self.textures)
        )

    def warnings(self) -> list[str]:
        name = self.obj_path.name
        out = [
            f"{name}: material library {lib.name!r} not found; its materials are shown neutral grey"
            for lib in self.libraries
            if lib.path is None
        ]
        if self.undefined and all(lib.path is not None for lib in self.libraries):
            out.append(
                f"{name}: {len(self.undefined)} material(s) defined in no material library "
                f"({', '.join(self.undefined[:3])}); shown neutral grey"
            )
        out += [
            f"{name}: material {t.material!r}: texture {t.raw!r} not found; shown neutral grey"
            for t in self.textures
            if t.path is None and t.key.lower() == "map_kd"
        ]
        out += [
            f"{name}: material {t.material!r}: {t.key} {t.raw!r} not found; ignored"
            for t in self.textures
            if t.path is None and t.key.lower() != "map_kd"
        ]
        return out


def _candidates(raw: str, folder: Path, also: Path) -> list[Path]:
    """Where a referenced file may be: as written, with Windows separators, or by its bare name."""
    cleaned = raw.strip().strip('"')
    unix = cleaned.replace("\\", "/")
    base = PureWindowsPath(cleaned).name
    return [folder / unix if not Path(unix).is_absolute() else Path(unix), folder / base, also / base]


def _find(raw: str, folder: Path, also: Path) -> tuple[Path | None, bool]:
    candidates = _candidates(raw, folder, also)
    for i, p in enumerate(candidates):
        if p.is_file():
            return p.resolve(), i == 0 and raw == raw.strip() and "\\" not in raw
    return None, False


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _split_options(rest: str) -> tuple[str, str]:
    """``-s 2 2 1 -bm 0.5 tex/a b.png`` -> (``-s 2 2 1 -bm 0.5``, ``tex/a b.png``)."""
    tokens = rest.split()
    i = 0
    while i < len(tokens) - 1 and tokens[i].lower() in OPTION_ARGS:
        lo, hi = OPTION_ARGS[tokens[i].lower()]
        j = min(i + 1 + lo, len(tokens) - 1)
        while j < len(tokens) - 1 and j - i - 1 < hi and _is_number(tokens[j]):
            j += 1
        i = j
    return " ".join(tokens[:i]), " ".join(tokens[i:])


def parse_mtl(path: Path, obj_dir: Path) -> tuple[MtlLine, ...]:
    lines = []
    material = None
    for text in path.read_text(errors="replace").splitlines():
        parts = text.strip().split(None, 1)
        key = parts[0] if parts else ""
        if key.lower() == "newmtl" and len(parts) > 1:
            material = parts[1].strip()
        texture = None
        if key.lower() in TEXTURE_KEYS and len(parts) > 1 and material is not None:
            options, raw = _split_options(parts[1])
            found, as_written = _find(raw, path.parent, obj_dir)
            texture = TextureRef(material, key, options, raw, found, as_written)
        lines.append(MtlLine(material, text, texture))
    return tuple(lines)


_REFS_READ: dict[tuple[str, int, int, int], tuple[tuple[str, ...], tuple[str, ...]]] = {}  # by path and stat


def _obj_refs(path: Path) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(every mtllib line's value, the usemtl names in order of first use): one regex pass over the file, kept
    for the process while the file is unchanged (a job reads it for its mesh and again for its renderer)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    kept = _REFS_READ.get(key)
    if kept is not None:
        return kept
    libs: dict[str, None] = {}
    used: dict[str, None] = {}
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        for m in _REFS.finditer(mm):
            value = m.group(2).decode("utf-8", "replace")
            (used if m.group(1) == b"usemtl" else libs).setdefault(value, None)
    refs = tuple(libs), tuple(used)
    _REFS_READ.clear()  # one file's at a time: a process renders one mesh
    _REFS_READ[key] = refs
    return refs


def scan_obj(path: Path) -> ObjMaterials:
    """The OBJ's mtllib and usemtl references, each resolved (the libraries and their textures on disk)."""
    values, used = _obj_refs(path)
    libs: list[str] = []
    for value in values:  # several libraries may share one line; a name with spaces is taken whole if it exists
        names = [value] if _find(value, path.parent, path.parent)[0] else value.split()
        libs += [n for n in names if n not in libs]
    libraries = []
    for name in libs:
        found, as_written = _find(name, path.parent, path.parent)
        as_written = as_written and not Path(name).is_absolute()
        libraries.append(MtlLibrary(name, found, as_written, parse_mtl(found, path.parent) if found else ()))
    return ObjMaterials(path, tuple(libraries), tuple(used))


def render_mtl(mats: ObjMaterials) -> str:
    """One MTL for the copy: absolute texture paths, grey where a colour texture or material is missing."""
    out: list[str] = []
    for lib in mats.libraries:
        grey: set[str] = set()
        current = None
        for ln in lib.lines:
            if ln.material != current:
                if current in grey:
                    out.append(GREY_KD)
                current = ln.material
            t = ln.texture
            if t is None:
                out.append(ln.text)
            elif t.path is not None:
                out.append(" ".join(p for p in (t.key, t.options, str(t.path)) if p))
            elif t.key.lower() == "map_kd":
                grey.add(t.material)
        if current in grey:
            out.append(GREY_KD)
    for name in mats.undefined:
        out += [f"newmtl {name}", GREY_KD]
    return "\n".join(out) + "\n"


def _rewrite_obj(src: Path, dst: Path, offset_file: np.ndarray) -> None:
    """Stream the OBJ: ``v`` lines recentred in float64, mtllib pointing at the copy's MTL."""
    ox, oy, oz = (float(c) for c in offset_file)
    tmp = temp_name(dst)
    with open(src, "rb") as fi, open(tmp, "wb", buffering=1 << 22) as fo:
        fo.write(b"mtllib " + COPY_MTL.encode() + b"\n")
        for line in fi:
            head = line[:2]
            if head == b"v " or head == b"v\t":
                p = line.split()
                rest = b" " + b" ".join(p[4:]) if len(p) > 4 else b""
                fo.write(b"v %.6f %.6f %.6f%s\n" % (float(p[1]) - ox, float(p[2]) - oy, float(p[3]) - oz, rest))
            elif not line.lstrip().startswith(b"mtllib"):
                fo.write(line)
    publish(tmp, dst)


def render_copy(path: Path, sha256: str, mats: ObjMaterials, offset_file: np.ndarray) -> Path:
    """The recentred, self-contained copy in the cache (written once per mesh and offset)."""
    d = cache_dir("obj", sha256, tuple(offset_file.tolist()), COPY_VERSION)
    atomic_write(d / COPY_MTL, render_mtl(mats).encode(), durable=False)  # cheap; follows textures appearing later
    dst = d / path.name
    if not dst.exists():
        _rewrite_obj(path, dst, offset_file)
    return dst
