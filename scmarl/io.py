"""File helpers shared across the package: atomic writes, JSON-safe values and loading torch
files that may only hold plain data.

Atomic writes: the content is written to a temporary file created fresh beside the target
(:func:`tempfile.mkstemp`: a new name, ``O_EXCL``, so a file or link planted in the folder is
never written through) and then moved over it with :func:`os.replace` (atomic on POSIX and
Windows within one file system; it replaces a link at the target, it does not follow it), so a
reader sees the old file or the new one, never a half-written one, and a failed write leaves the
old one. Appends (:func:`append_text`) refuse a link (``O_NOFOLLOW``), and
:func:`refuse_links` refuses a folder that holds links where files belong (a run folder
received from someone else).

:func:`load_plain` is ``torch.load(weights_only=True)``: torch's restricted unpickler builds
tensors, plain containers, numbers and strings only and refuses every other object before any of
it runs. Its failures are one exception type, :class:`PlainLoadError`, that says whether the file
held an object (``holds_objects``) or was damaged, with the line of torch's message that matters.

Examples:
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "sub" / "a.txt"
    >>> atomic_write_text(p, "hello")
    >>> p.read_text(), sorted(x.name for x in p.parent.iterdir())
    ('hello', ['a.txt'])
    >>> json_safe({"hidden": (64, 64), "lr": 1e-5, "zone": None})
    {'hidden': [64, 64], 'lr': 1e-05, 'zone': None}
"""

from __future__ import annotations

import codecs
import csv
import io
import itertools
import json
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch

__all__ = [
    "PlainLoadError",
    "append_text",
    "atomic_save_figure",
    "atomic_write",
    "atomic_write_text",
    "first_line",
    "json_safe",
    "load_module_state",
    "load_optimiser_state",
    "load_plain",
    "numbered_csv_rows",
    "refuse_links",
]

#: Phrases of torch's restricted unpickler that mean "this file holds an object" (anything else
#: it raises means the bytes are damaged).
OBJECT_REFUSAL_MARKERS = ("unsupported global", "unsupported class", "trying to call reduce")
#: Lines of torch's restricted-unpickler message that say nothing about the file.
TORCH_BOILERPLATE = ("Weights only load failed", "Please file an issue", "Check the documentation")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> None:
    """Call ``write(tmp)`` to write the content to a fresh temporary file, then move it to
    ``path``; on any failure the temporary file is removed and ``path`` is left as it was.

    The temporary file keeps ``path``'s extension (``.png``: figure writers read it) and gets
    the permissions a new file would (the umask's). The parent folder is created when missing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}"
    )
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def append_text(path: str | Path, text: str) -> None:
    """Append ``text`` to ``path`` (created when missing), never through a link.

    Raises:
        ValueError: ``path`` is a link.
    """
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as err:
        if Path(path).is_symlink():
            raise ValueError(f"{path} is a link; it is not written through") from None
        raise err
    with os.fdopen(fd, "a", encoding="utf-8") as f:
        f.write(text)


def refuse_links(folder: str | Path, what: str = "folder") -> None:
    """Refuse a ``folder`` that holds a symbolic link pointing outside it (anywhere inside it;
    the folder itself may be a link): its files would be written through the link, outside the
    folder. Links that stay inside (wandb's ``latest-run``) are its own business.

    Raises:
        ValueError: one line naming the first such link and where it points.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> refuse_links(d / "absent"), refuse_links(d)
        (None, None)
        >>> (d / "run-1").mkdir(); (d / "latest-run").symlink_to("run-1")
        >>> refuse_links(d)
        >>> (d / "metrics.jsonl").symlink_to(d.parent / "elsewhere")
        >>> refuse_links(d, "run folder")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: ... holds a link, metrics.jsonl → ...; a run folder holds no links ...
    """
    root = Path(folder)
    if not root.is_dir():
        return
    inside = Path(os.path.realpath(root))
    for dirpath, dirnames, filenames in os.walk(root):
        for name in sorted(dirnames + filenames):
            p = Path(dirpath) / name
            if p.is_symlink() and not Path(os.path.realpath(p)).is_relative_to(inside):
                raise ValueError(
                    f"{root} holds a link, {p.relative_to(root)} → {os.readlink(p)}; a {what} "
                    "holds no links out of it: remove it, or use another folder"
                )


def atomic_save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write a matplotlib figure to ``path`` atomically (:func:`atomic_write`) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        atomic_write(path, lambda p: fig.savefig(p, dpi=dpi))
    finally:
        plt.close(fig)
    return path


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda p: p.write_text(text))


def json_safe(value: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """``value`` as JSON would give it back: tuples → lists, mapping keys → str.

    Args:
        value: nested dicts, lists, tuples, numbers, strings, booleans, ``None``.
        default: what to make of any other object (e.g. ``str``); ``None``: refuse it.

    Raises:
        TypeError: an object JSON cannot hold, without ``default``.
    """
    return json.loads(json.dumps(value, allow_nan=True, default=default))


def first_line(err: BaseException) -> str:
    """The first line of an exception's message (its type name when it has none)."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


class PlainLoadError(ValueError):
    """:func:`load_plain` could not read a file.

    Attributes:
        path: the file.
        detail: what torch said, in one line.
        holds_objects: the file holds objects other than tensors and plain data (refused unread);
            otherwise its bytes are damaged or not a torch file.
    """

    def __init__(self, path: Path, detail: str, holds_objects: bool):
        super().__init__(f"{path}: {detail}")
        self.path, self.detail, self.holds_objects = path, detail, holds_objects


def load_plain(path: str | Path, map_location: Any = None) -> Any:
    """``torch.load(path, weights_only=True)``: tensors and plain data, never code.

    Raises:
        PlainLoadError: the file holds another object, or cannot be read.
    """
    import pickle

    import torch

    path = Path(path)
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        lines = [x.strip() for x in str(err).splitlines() if x.strip()]
        refusal = [x for x in lines if any(m in x.lower() for m in OBJECT_REFUSAL_MARKERS)]
        if refusal:
            raise PlainLoadError(path, refusal[0], holds_objects=True) from None
        detail = [x for x in lines if not x.startswith(TORCH_BOILERPLATE)] or lines
        raise PlainLoadError(path, detail[0] if detail else repr(err), False) from None
    except Exception as err:  # torch raises several types for a damaged file
        raise PlainLoadError(path, f"{type(err).__name__}: {first_line(err)}", False) from err


#: A line break as the ``csv`` module counts lines (``open(..., newline="")``).
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_LINE_BREAK_BYTES = re.compile(rb"\r\n|\r|\n")


def numbered_csv_rows(
    path: str | Path, limit: int | None = None, *, what: str = "weather file"
) -> list[tuple[int, list[str]]]:
    """The CSV rows of ``path`` with the 1-based line each starts on (the first ``limit`` only).

    A UTF-8 byte-order mark at the start is skipped. The ``csv`` module reads strictly (an
    unterminated quote or a stray character after a closing quote is an error).

    Args:
        path: the file.
        limit: read only this many rows.
        what: how messages name the file's kind (``"not a text weather file"``).

    Raises:
        ValueError: the file is not UTF-8 text (or holds NUL bytes) or not CSV, naming it and
            the line (of the row, for a CSV error).
    """
    path = Path(path)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        offset = e.start + (len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0)
        line = len(_LINE_BREAK_BYTES.findall(data, 0, offset)) + 1
        raise ValueError(f"{path}, line {line}: not a text {what} (not UTF-8: {e})") from None
    nul = text.find("\x00")
    if nul >= 0:
        line = len(_LINE_BREAK.findall(text, 0, nul)) + 1
        raise ValueError(f"{path}, line {line}: not a text {what} (holds NUL bytes)")
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    out: list[tuple[int, list[str]]] = []
    start = 1
    try:
        for row in itertools.islice(reader, limit):
            out.append((start, row))
            start = reader.line_num + 1
    except csv.Error as e:
        raise ValueError(f"{path}, line {start}: not a CSV {what} ({e})") from None
    return out


def csv_columns(
    where: str, header: Sequence[str], known: Sequence[str], required: Sequence[str]
) -> dict[str, int]:
    """Column name → index of a CSV header row whose names must be among ``known``, each once,
    with every ``required`` one present.

    Raises:
        ValueError: ``where`` (file and line), then the column: unknown, duplicate or missing.

    Examples:
        >>> csv_columns("f.csv, line 1", ["b", " a"], known=("a", "b", "c"), required=("a",))
        {'b': 0, 'a': 1}
        >>> csv_columns("f.csv, line 1", ["a", "a"], known=("a",), required=())
        Traceback (most recent call last):
        ...
        ValueError: f.csv, line 1, column 2 ('a'): duplicate column (also column 1)
    """
    index: dict[str, int] = {}
    for j, name in enumerate(h.strip() for h in header):
        if name not in known:
            raise ValueError(
                f"{where}, column {j + 1} ({name!r}): unknown column; valid: {', '.join(known)}"
            )
        if name in index:
            raise ValueError(
                f"{where}, column {j + 1} ({name!r}): duplicate column (also column "
                f"{index[name] + 1})"
            )
        index[name] = j
    for name in required:
        if name not in index:
            raise ValueError(f"{where}, column {name!r}: missing column")
    return index


def csv_records(
    path: str | Path, rows: Sequence[tuple[int, list[str]]], columns: dict[str, int]
) -> Iterator[tuple[int, str, dict[str, str]]]:
    """The body rows of a CSV file as (line, ``"FILE, line N"``, column name → stripped cell),
    blank lines skipped, a missing trailing cell read as empty.

    Raises:
        ValueError: a row with more cells than the header.
    """
    width = len(columns)
    for line, row in rows:
        if not any(cell.strip() for cell in row):
            continue  # blank line
        where = f"{path}, line {line}"
        if len(row) > width:
            raise ValueError(
                f"{where}, column {width + 1}: {len(row)} values but {width} columns in the header"
            )
        yield line, where, {c: (row[j].strip() if j < len(row) else "") for c, j in columns.items()}


def csv_number(
    text: str, where: str, column: str, what: str | None = None, hint: str = ""
) -> float:
    """A finite number from a stripped CSV cell (an empty cell is an error, not a gap).

    Args:
        text: the cell.
        where: the file and line (``"f.csv, line 3"``).
        column: the column's name.
        what: what the value is, for the message (``None``: "value").
        hint: added to the message of an empty cell.

    Raises:
        ValueError: naming file, line and column: an empty cell, not a number, not finite.

    Examples:
        >>> csv_number("2.5", "f.csv, line 2", "et0_mm")
        2.5
        >>> csv_number("x", "f.csv, line 2", "theta", "θ")
        Traceback (most recent call last):
        ...
        ValueError: f.csv, line 2, column 'theta': θ 'x' is not a number
    """
    at = f"{where}, column {column!r}"
    if not text:
        raise ValueError(f"{at}: empty {what or 'value'}{hint}")
    named = f"{what} {text!r}" if what else repr(text)
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{at}: {named} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{at}: {named} is not finite")
    return v


def load_module_state(module: torch.nn.Module, state: Any, source: str | Path) -> None:
    """``module.load_state_dict(state)`` after checking that ``state`` fits ``module``.

    A checkpoint that is plain data (so it loads safely) can still hold tensors that do not
    belong to these settings: of another field, another network size, or edited in an older
    checkpoint without a state hash. torch would stop with a traceback on a size mismatch and
    would load NaN weights silently; this names the file and the tensor instead.

    Args:
        module: the freshly built module the state is for.
        state: the state dict from the checkpoint.
        source: the file it came from (for the message).

    Raises:
        ValueError: ``state`` is not a dict of tensors, lacks or adds keys, or holds a tensor of
            another shape or dtype kind, or non-finite values.

    Examples:
        >>> import torch
        >>> net = torch.nn.Linear(2, 1)
        >>> load_module_state(net, {"weight": torch.ones(1, 2), "bias": torch.zeros(1)}, "a.pt")
        >>> load_module_state(net, {"weight": torch.ones(3, 2), "bias": torch.zeros(1)}, "a.pt")
        ... # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: a.pt: tensor 'weight' has shape (3, 2), these settings build (1, 2): ...
    """
    expected = module.state_dict()
    if not isinstance(state, Mapping):
        raise ValueError(f"{source}: the weights are a {type(state).__name__}, not a state dict")
    missing = [k for k in expected if k not in state]
    extra = [k for k in state if k not in expected]
    if missing or extra:
        names = ", ".join(repr(k) for k in (missing or extra)[:3])
        raise ValueError(
            f"{source}: the weights {'lack' if missing else 'hold unknown'} tensor(s) {names}"
            f"{' …' if len(missing or extra) > 3 else ''}: the checkpoint belongs to another "
            "algorithm or network layout"
        )
    for key, want in expected.items():
        got = state[key]
        _check_tensor_fits(got, want, f"{source}: tensor {key!r}")
    module.load_state_dict(state)


def load_optimiser_state(
    optimiser: torch.optim.Optimizer, state: Any, source: str | Path, group: str
) -> None:
    """``optimiser.load_state_dict(state)`` after checking each moment tensor fits its parameter.

    torch checks the count of parameters per group, not the shapes of the stored moments, which
    would fail later, inside the first optimiser step.

    Raises:
        ValueError: naming ``source``, ``group`` and what does not fit.
    """
    import torch

    where = f"{source}: optimiser of {group!r}"
    if not isinstance(state, Mapping) or not isinstance(state.get("param_groups"), list | tuple):
        raise ValueError(f"{where} is not an optimiser state")
    params = [p for g in optimiser.param_groups for p in g["params"]]
    stored = [i for g in state["param_groups"] for i in (g.get("params") or [])]
    if len(stored) != len(params):
        raise ValueError(
            f"{where} holds {len(stored)} parameters, these settings build {len(params)}: "
            "the checkpoint belongs to other settings"
        )
    moments = state.get("state") or {}
    if not isinstance(moments, Mapping):
        raise ValueError(f"{where} is not an optimiser state")
    for index, param in zip(stored, params, strict=True):
        for name, value in (moments.get(index) or {}).items():
            if isinstance(value, torch.Tensor) and value.ndim > 0:
                _check_tensor_fits(value, param.detach(), f"{where}: moment {name!r}")
    try:
        optimiser.load_state_dict(state)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{where} does not fit these settings ({err})") from None


def _check_tensor_fits(got: Any, want: torch.Tensor, where: str) -> None:
    import torch

    if not isinstance(got, torch.Tensor):
        raise ValueError(f"{where} is a {type(got).__name__}, not a tensor")
    if tuple(got.shape) != tuple(want.shape):
        raise ValueError(
            f"{where} has shape {tuple(got.shape)}, these settings build {tuple(want.shape)}: "
            "the checkpoint belongs to other settings (another field, zone count or network size)"
        )
    if got.is_floating_point() != want.is_floating_point() or got.is_complex():
        raise ValueError(f"{where} is of dtype {got.dtype}, expected {want.dtype}")
    if got.is_floating_point() and not bool(got.isfinite().all()):
        raise ValueError(
            f"{where} holds non-finite values (NaN or inf): the run diverged; train it again "
            "(another seed or a smaller lr)"
        )
