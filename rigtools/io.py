"""File IO shared by every command: atomic writes, output-path guards, TUM trajectories.

No output is ever half-written: everything goes to a temporary name in the destination folder
and is renamed into place only when complete. Nothing the user gave is overwritten.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import InputError
from .se3 import tum_row_from_transform


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` only if the block succeeds.

    The temporary keeps ``path``'s suffix so that writers which dispatch on it (``np.save``,
    image writers) behave. On any exception the temporary is removed and ``path`` is untouched.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError("output folder does not exist", source=parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def replace_folder(tmp: str | Path, folder: str | Path) -> None:
    """Put the complete folder ``tmp`` at ``folder`` with renames only.

    An existing ``folder`` is first renamed to ``.NAME.old`` (removed at the end), so a crash at
    any moment leaves a complete folder under one of the two names.
    """
    tmp, folder = Path(tmp), Path(folder)
    old = folder.with_name(f".{folder.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if folder.exists():
        folder.rename(old)
    tmp.rename(folder)
    shutil.rmtree(old, ignore_errors=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def save_npy_atomic(path: str | Path, array: np.ndarray) -> None:
    """``np.save`` atomically (no pickles: ``allow_pickle=False``)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array, allow_pickle=False)


def check_output(out: str | Path, *inputs: str | Path | None, parent_must_exist: bool = True,
                 also_writes: tuple[str | Path, ...] = ()) -> Path:
    """Refuse an output path that would overwrite one of the user's inputs or write into an input
    folder (a dataset, an episode, a checkpoint, an image folder), that is a folder, or (unless the
    caller creates it) whose folder does not exist: checked before any work starts.

    Args:
        out: the output file.
        inputs: the user's input files and folders (None entries are skipped).
        parent_must_exist: refuse when ``out``'s folder does not exist.
        also_writes: further paths the command writes beside ``out`` (e.g. a report's .md and .png),
            checked against the inputs the same way.
    """
    out = Path(out)
    if out.is_dir():
        raise InputError("is a folder; give a file name for the output", source=out)
    parent = out.parent if str(out.parent) else Path(".")
    if parent_must_exist and not parent.is_dir():
        raise InputError("output folder does not exist", source=parent)
    for path in (out, *map(Path, also_writes)):
        where = path.resolve()
        for given in inputs:
            if given is None or not Path(given).exists():
                continue
            g = Path(given).resolve()
            if where == g:
                raise InputError("output would overwrite an input file; choose another --out", source=path)
            if g.is_dir() and g in where.parents:
                raise InputError(f"output would be written inside the input folder {given}; choose another --out",
                                 source=path)
    return out


def tree_fingerprint(path: str | Path) -> str:
    """A short hash of a file's or a folder tree's files (relative path, size, modification time
    in ns): changes when any file is replaced, added or removed; reading no file's contents keeps it
    cheap for datasets of many images. Hidden entries (temporaries) are skipped."""
    import hashlib

    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*")
                                                 if p.is_file() and not any(part.startswith(".") for part in
                                                                            p.relative_to(path).parts))
    for f in files:
        st = f.stat()
        h.update(f"{f.relative_to(path) if f != path else f.name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def check_outside(out: str | Path, *sources: str | Path, what: str = "the recording it imports") -> None:
    """Refuse an output folder that is one of ``sources`` or lies inside one (inputs are never modified)."""
    out = Path(out).resolve()
    for s in sources:
        s = Path(s).resolve()
        if out == s or s in out.parents:
            raise InputError(f"must not be inside {what}", source=out)


def check_new_folder(out: str | Path, *sources: str | Path, what: str = "the recording it imports") -> Path:
    """Refuse an output folder that exists with something in it, lies inside one of ``sources``
    (``check_outside``), or whose parent does not exist: checked before any work starts."""
    out = Path(out)
    check_outside(out, *sources, what=what)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("exists and is not an empty folder; use a new --out", source=out)
    if not out.parent.is_dir():
        raise InputError("output folder's parent does not exist", source=out.parent)
    return out


@contextlib.contextmanager
def staged_folder(out: str | Path, *, tag: str = "writing") -> Iterator[Path]:
    """Yield a hidden folder beside ``out``; it becomes ``out`` (``replace_folder``) only when the
    block completes, and is removed on any exception."""
    out = Path(out)
    tmp = out.parent / f".{out.name}.{tag}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def format_tum(t_s: np.ndarray, T_world_cam: np.ndarray, *, t_ref_s: int = 0) -> str:
    """TUM trajectory text: one ``t x y z qx qy qz qw`` line per pose.

    Args:
        t_s: (N,) timestamps in seconds, relative to ``t_ref_s``.
        T_world_cam: (N, 4, 4) poses.
        t_ref_s: whole seconds added back in decimal (Unix times keep their nanoseconds).
    """
    from .logs import absolute_time_text

    rows = tum_row_from_transform(T_world_cam)  # (N, 7)
    lines = [absolute_time_text(t, t_ref_s) + " " + " ".join(f"{v:.12f}" for v in row)
             for t, row in zip(np.asarray(t_s), rows)]
    return "\n".join(lines) + "\n"


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory: returns ``t_s (N,)`` and ``rows (N, 7)`` as ``x y z qx qy qz qw``.

    Lines starting with ``#`` and blank lines are skipped.
    """
    t, rows = [], []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != 8:
            raise InputError(f"line {lineno}: a TUM pose has 8 numbers (t x y z qx qy qz qw), got {len(parts)}",
                             source=path)
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise InputError(f"line {lineno}: not a number", source=path) from None
        t.append(vals[0])
        rows.append(vals[1:])
    return np.array(t), np.array(rows).reshape(-1, 7)


_STDERR_LOCK = threading.Lock()
# the decoders' own messages that mean the pixels are not all there (libjpeg fills the rest with grey)
_TRUNCATED = ("premature end", "truncated")


def decode_image(data: bytes | np.ndarray, flags: int) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` with what libpng / libjpeg print on the process's stderr captured, not shown.

    OpenCV's decoders write to file descriptor 2 directly ("libpng error: Read Error", "Premature end
    of JPEG file"): a command's one-line error would get a second line, and a truncated JPEG still
    decodes (its missing rows grey), so a bad file would pass as an image without the target.

    Returns:
        (image or None, the decoder's messages, stripped; "" when it said nothing).
    """
    import cv2

    buf = np.frombuffer(data, np.uint8) if isinstance(data, (bytes, bytearray)) else data
    with _STDERR_LOCK, tempfile.TemporaryFile() as tmp:    # fd 2 is the process's: one redirect at a time
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            img = cv2.imdecode(buf, flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        said = tmp.read().decode("utf-8", "replace")
    # OpenCV's own log lines ("[ WARN:0@0.03] global grfmt_png.cpp:678 read_from_io ...") keep only their words
    said = re.sub(r"\[ ?\w+:[^\]]*\] global \S+ \S+ ", "", said)
    return img, " ".join(said.split())


def decoded_whole(img: np.ndarray | None, said: str) -> bool:
    """Whether ``decode_image``'s (image, messages) is a whole image: decoded, and no message of missing data."""
    return img is not None and not any(s in said.lower() for s in _TRUNCATED)


def read_image(path: str | Path, flags: int, *, what: str = "image") -> np.ndarray:
    """An image file decoded by ``decode_image``; InputError naming the file when it cannot be read,
    does not decode, or decodes only in part (the decoder's own words in the message)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read the {what}: {exc.strerror or exc}", source=path) from None
    img, said = decode_image(data, flags) if data else (None, "empty file")
    if not decoded_whole(img, said):
        why = f" ({said})" if said else ""
        raise InputError(f"cannot read the {what}: corrupt, truncated or not an image{why}", source=path)
    return img


@functools.cache
def _strict_yaml_loader():
    """A ``yaml.SafeLoader`` subclass whose mappings refuse a key given twice (built once)."""
    import yaml

    class _Strict(yaml.SafeLoader):
        pass

    def mapping(loader, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            try:
                twice = key in seen
            except TypeError:                  # an unhashable key: SafeLoader's own error below names it
                continue
            if twice:
                raise yaml.constructor.ConstructorError(None, None, f"found the key {key!r} twice in one mapping",
                                                        key_node.start_mark)
            seen.add(key)
        return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

    _Strict.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    return _Strict


def load_yaml(text: str):
    """``yaml.safe_load`` that refuses a mapping naming one key twice (PyYAML keeps the last one
    silently: a rig with ``width`` twice would be read as whichever came last). Raises
    ``yaml.YAMLError`` (a ``ConstructorError`` with the line of the second key)."""
    import yaml

    return yaml.load(text, Loader=_strict_yaml_loader())
