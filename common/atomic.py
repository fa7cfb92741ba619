"""Writing output files safely: atomic replacement, and zip files that carry a digest of every byte.

``atomic_write`` writes into a temporary file in the destination's directory, flushes and fsyncs it, then
renames it over the final name (and fsyncs the directory), so a reader, a crash or a full disk leaves either
the old file or no file under the final name, never a truncated one.  A write that fails (no space left,
a read-only file system) removes the temporary file and raises ``RunFailed`` with one line naming the file.

``seal_zip``/``open_sealed_zip`` protect the zip files cenav writes (``policy.pt``, ``policy.npz``): the
archive's comment, its last bytes, is ``cenav-sha256:`` and the SHA-256 of every byte before the digest
itself.  Zip readers (``numpy.load``, ``torch.load``) ignore the comment, so the files stay ordinary
archives; ``open_sealed_zip`` checks the digest first, so a single flipped bit anywhere in the file, or a
truncated file, is ``BadInput`` instead of a different policy or a traceback.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from common.errors import BadInput, RunFailed

DIGEST_TAG = b"cenav-sha256:"
DIGEST_HEX = 64
_EOCD = b"PK\x05\x06"  # zip end-of-central-directory signature
_EOCD_BYTES = 22  # its size without a comment
#: Largest sealed file ``open_sealed_zip`` reads into memory, bytes.
MAX_SEALED_BYTES = 1 << 30


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system can fsync a directory
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _describe(path: Path, exc: OSError) -> str:
    return f"{path}: cannot write ({exc.strerror or exc.__class__.__name__})"


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on a clean exit, make it ``path`` atomically.

    Args:
        path: The final name.
        mode: ``"w"`` (text) or ``"wb"`` (bytes).
        **open_kwargs: Passed to ``open`` (``encoding``, ``newline``).

    Raises:
        RunFailed: the file could not be written (no space left, read-only, ...); nothing is left behind.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode {mode!r} (expected 'w' or 'wb')")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise RunFailed(_describe(path, exc)) from None
    tmp = Path(tmp_name)
    with _replacing(tmp, path):
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)


@contextlib.contextmanager
def _replacing(tmp: Path, path: Path) -> Iterator[None]:
    """Run the block that fills ``tmp``; then ``tmp`` replaces ``path`` (and the directory is synced).

    Any failure removes ``tmp``; an ``OSError`` becomes one ``RunFailed`` line naming ``path``.
    """
    try:
        yield
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RunFailed(_describe(path, exc)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write(path: Path, data: bytes | str, encoding: str = "utf-8") -> None:
    """Write ``data`` (bytes, or text in ``encoding``) to ``path`` atomically (see ``atomic_open``)."""
    if isinstance(data, str):
        with atomic_open(path, "w", encoding=encoding, newline="") as fh:
            fh.write(data)
    else:
        with atomic_open(path, "wb") as fh:
            fh.write(data)


def atomic_write_with(path: Path, write: Callable[[Path], None]) -> None:
    """Let ``write(tmp)`` create a file (e.g. a figure's ``savefig``), then rename it to ``path``.

    Raises:
        RunFailed: as ``atomic_open``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    with _replacing(tmp, path):
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())


# --- zip files with a digest ---------------------------------------------------------------------------


def deflated_zip(archive: bytes, level: int = 1) -> bytes:
    """``archive`` (a zip) with every member deflated at zlib ``level``: the same members, names and order.

    A trained table is mostly repeated probabilities (rows still near their start, rows already
    decided), so it deflates to about a tenth; level 1 costs ~10 ms a megabyte.  ``numpy.load`` and
    ``torch.load`` read deflated members as they read stored ones.
    """
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(archive)) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as dst:
        for info in src.infolist():
            member = zipfile.ZipInfo(info.filename, date_time=info.date_time)
            member.compress_type, member.external_attr = zipfile.ZIP_DEFLATED, info.external_attr
            dst.writestr(member, src.read(info), compresslevel=level)
    return out.getvalue()


def seal_zip(archive: bytes) -> bytes:
    """``archive`` (a zip without a comment) with the digest comment appended.

    Raises:
        ValueError: ``archive`` does not end with a comment-less end-of-central-directory record.
    """
    eocd = archive[-_EOCD_BYTES:]
    if len(archive) < _EOCD_BYTES or eocd[:4] != _EOCD or eocd[-2:] != b"\x00\x00":
        raise ValueError("seal_zip: not a zip archive without a comment")
    comment_bytes = len(DIGEST_TAG) + DIGEST_HEX
    head = archive[:-2] + comment_bytes.to_bytes(2, "little") + DIGEST_TAG
    return head + hashlib.sha256(head).hexdigest().encode("ascii")


def open_sealed_zip(path: Path, what: str) -> bytes:
    """The bytes of the sealed zip ``path``, after checking its digest.

    Args:
        path: The file.
        what: What it is, for the error (e.g. ``policy``).

    Raises:
        BadInput: unreadable, too large, not sealed by cenav, truncated or altered.
    """
    try:
        size = path.stat().st_size
        if size > MAX_SEALED_BYTES:
            raise BadInput(f"{path}: {size} bytes, larger than any cenav {what} ({MAX_SEALED_BYTES} bytes)")
        data = path.read_bytes()
    except OSError as exc:
        raise BadInput(f"{path}: cannot read ({exc.strerror or exc.__class__.__name__})") from None
    tail = len(DIGEST_TAG) + DIGEST_HEX
    head, digest = data[:-DIGEST_HEX], data[-DIGEST_HEX:]
    if len(data) < _EOCD_BYTES + tail or head[-len(DIGEST_TAG) :] != DIGEST_TAG:
        raise BadInput(
            f"{path}: not a cenav {what} file with a digest (truncated, or written by another program)"
        )
    if hashlib.sha256(head).hexdigest().encode("ascii") != digest:
        raise BadInput(f"{path}: corrupted {what} file (its SHA-256 digest does not match its contents)")
    _check_unpacked_size(data, path, what)
    return data


def _check_unpacked_size(data: bytes, path: Path, what: str) -> None:
    """Refuse an archive whose members would unpack to more than ``MAX_SEALED_BYTES`` (a deflated member
    may stand for a thousand times its size): readers stop at each member's declared size.  A file that is
    no zip at all is left to its reader, which names what it expected."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            unpacked = sum(info.file_size for info in archive.infolist())
    except (zipfile.BadZipFile, ValueError, EOFError):
        return
    if unpacked > MAX_SEALED_BYTES:
        raise BadInput(f"{path}: would unpack to {unpacked} bytes, more than any cenav {what} ({MAX_SEALED_BYTES} bytes)")
