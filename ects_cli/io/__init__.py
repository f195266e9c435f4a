"""Readers and writers: files <-> Scene. The only place that touches model files.

Each format module offers ``read(path, **options) -> Scene`` and
``write(scene, folder, **options) -> None`` (``folder`` exists and is empty; the caller
makes the write atomic). ``load_model`` detects the format; ``save_model`` writes into a
temporary folder and moves it into place.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from ..errors import ModelError
from ..scene import Scene
from .atomic import atomic_output_dir

INPUT_FORMATS = ("colmap", "bundler", "vgg", "bal")
OUTPUT_FORMATS = ("colmap", "colmap-text", "bundler", "vgg", "ply")


def detect_format(path: str | os.PathLike) -> str:
    """Name the format of a model path: 'colmap', 'bundler', 'vgg' or 'bal'."""
    p = Path(path)
    if not p.exists():
        raise ModelError(path, "no such file or folder")
    if p.is_file():
        name = p.name.lower()
        if name.endswith(".out"):
            return "bundler"
        if name.endswith(".txt"):
            with open(p, "rb") as fh:
                head = fh.read(64)
            if head.startswith(b"# Bundle file"):
                return "bundler"
            return "bal"
        if name.endswith((".xy", ".mat", ".nview-corners")) or name == "nview-corners":
            return "vgg"
        if name in {f"{n}{e}" for n in ("cameras", "images", "points3d")
                    for e in (".bin", ".txt")}:
            return "colmap"     # one file of a COLMAP model: the reader takes its folder
        raise ModelError(path, "unknown model format (expected a COLMAP folder, a Bundler "
                               ".out, a VGG folder or a BAL .txt); use --input-format")
    names = {q.name for q in p.iterdir()}
    if {"cameras.bin", "images.bin", "points3D.bin"} <= names or \
            {"cameras.txt", "images.txt", "points3D.txt"} <= names or \
            "cameras.bin" in names or "cameras.txt" in names:
        return "colmap"        # an incomplete model: the COLMAP reader names what is missing
    for sub in ("sparse/0", "sparse"):
        q = p / sub
        if q.is_dir() and ({"cameras.bin", "cameras.txt"} & {x.name for x in q.iterdir()}):
            return "colmap"
    if any(n.endswith(".out") for n in names) or \
            ((p / "bundle").is_dir() and any(q.suffix == ".out" for q in (p / "bundle").iterdir())):
        return "bundler"
    if "viff.xy" in names or (p / "2D").is_dir() or \
            any(n.endswith(".nview-corners") or n == "nview-corners" for n in names):
        return "vgg"
    if any(n.endswith(".P") for n in names):
        return "vgg"
    txt = sorted(n for n in names if n.endswith(".txt"))
    if len(txt) == 1:
        return detect_format(p / txt[0])
    if txt:
        # several BAL problems often share a folder: which one is the model is the user's call
        shown = ", ".join(txt[:3]) + (", ..." if len(txt) > 3 else "")
        raise ModelError(path, f"{len(txt)} .txt files ({shown}) and no COLMAP, Bundler or "
                               "VGG files: name the model file (a BAL .txt or a Bundler .out)")
    raise ModelError(path, "unknown model format (no COLMAP, Bundler, VGG or BAL files found); "
                           "use --input-format")


def load_model(path: str | os.PathLike, input_format: str | None = None, **options) -> Scene:
    """Read a model into a Scene; the format is detected unless ``input_format`` is given."""
    fmt = input_format or detect_format(path)
    if not Path(path).exists():
        raise ModelError(path, "no such file or folder")
    if fmt == "colmap":
        from . import colmap as mod
    elif fmt == "bundler":
        from . import bundler as mod
    elif fmt == "vgg":
        from . import vgg as mod
    elif fmt == "bal":
        from . import bal as mod
    else:
        raise ModelError(path, f"unknown input format {fmt!r} (one of {', '.join(INPUT_FORMATS)})")
    scene = mod.read(path, **options)
    scene.meta["read_paths"] = list(dict.fromkeys([str(path), *scene.meta.get("read_paths", ())]))
    scene.validate()
    from ..scene import check_values

    check_values(scene)
    return scene


def would_read(path: str | os.PathLike, input_format: str | None = None) -> tuple[str, ...]:
    """The files and folders a reader of ``path`` will read, found without reading it (for
    the output check before reading): ``path``; for COLMAP and VGG the model's folder
    (the folder of a file named, a VGG ``2D/``'s parent), COLMAP's model folder (e.g.
    ``sparse/0``) and VGG's ``2D/`` and ``3D/``; a Bundler model's ``.out``, ``list.txt``
    and the images it names. The readers report the full list after reading (``input_paths``)."""
    p = Path(path)
    paths = [str(p)]
    try:
        fmt = input_format or detect_format(p)
    except ModelError:
        return tuple(paths)
    if fmt == "bundler":
        from .bundler import would_read as bundler_reads

        paths += bundler_reads(p)
        return tuple(paths)
    root = p.parent if p.is_file() else p
    if fmt == "vgg" and root.name == "2D":
        root = root.parent
    paths.append(str(root))
    if fmt == "colmap":
        from .colmap import find_model_dir

        with contextlib.suppress(ModelError):
            paths.append(str(find_model_dir(p)[0]))     # e.g. sparse/0
    elif fmt == "vgg":
        paths += [str(root / d) for d in ("2D", "3D") if (root / d).is_dir()]
    return tuple(paths)


def input_paths(scene: Scene) -> tuple[str, ...]:
    """Every file and folder the reader of ``scene`` read (``meta["read_paths"]``, set by
    each reader: the model folder, e.g. ``sparse/0``, VGG's ``2D/`` and ``3D/``, Bundler's
    ``list.txt`` and images), or the path it was read from; ``()`` for a scene not read
    from files. The output rule (``atomic.input_conflict``) is checked against these."""
    paths = list(scene.meta.get("read_paths") or ())
    if scene.meta.get("path"):
        paths.insert(0, str(scene.meta["path"]))
    return tuple(dict.fromkeys(paths))


def write_model(scene: Scene, folder: str | os.PathLike, fmt: str, **options) -> None:
    """Write a Scene into an existing folder in the given output format (not atomic)."""
    folder = Path(folder)
    if fmt in ("colmap", "colmap-text"):
        from . import colmap
        colmap.write(scene, folder, binary=(fmt == "colmap"), **options)
    elif fmt == "bundler":
        from . import bundler
        bundler.write(scene, folder, **options)
    elif fmt == "vgg":
        from . import vgg
        vgg.write(scene, folder, **options)
    elif fmt == "ply":
        from . import ply
        ply.write(scene, folder / "points.ply")
    else:
        raise ModelError(folder, f"unknown output format {fmt!r} (one of {', '.join(OUTPUT_FORMATS)})")


def check_writable(scene: Scene, fmt: str | None, out: str | os.PathLike) -> None:
    """Refuse, before any computing, a scene that ``fmt`` cannot hold (``--format vgg`` on
    a distorted model, Bundler without a single focal length): ModelError naming ``out``.
    The writers check the same again when writing."""
    fmt = fmt or default_output_format(scene)
    try:
        if fmt == "vgg":
            from .vgg.writer import _file_P

            _file_P(scene, Path(out))
        elif fmt == "bundler":
            from .bundler import _bundler_intrinsics

            _bundler_intrinsics(scene, Path(out))
        elif fmt not in OUTPUT_FORMATS:
            raise ModelError(out, f"unknown output format {fmt!r} (one of "
                                  f"{', '.join(OUTPUT_FORMATS)})")
    except ModelError as err:
        raise ModelError(out, f"--format {fmt}: {err.problem}") from None


def default_output_format(scene: Scene) -> str:
    """The output format of the input's family: VGG stays VGG, Bundler/BAL become Bundler."""
    src = scene.meta.get("format", "colmap")
    return {"colmap": "colmap", "bundler": "bundler", "bal": "bundler", "vgg": "vgg"}.get(src, "colmap")


def save_model(scene: Scene, out: str | os.PathLike, fmt: str | None = None,
               overwrite: bool = False, **options) -> Path:
    """Write a Scene to a new folder ``out`` atomically; returns the folder."""
    fmt = fmt or default_output_format(scene)
    check_writable(scene, fmt, out)
    with atomic_output_dir(out, overwrite=overwrite, inputs=input_paths(scene)) as tmp:
        write_model(scene, tmp, fmt, **options)
    return Path(out)
