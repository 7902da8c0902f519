"""Training checkpoints that can be shared: loading one never runs code.

A checkpoint (``checkpoints/last.pt`` in a run folder) is a ``torch.save`` of a dict that holds
only tensors, plain containers (dict, list, tuple), numbers, strings, booleans and ``None``:

* ``update``, ``agents`` (state dict), ``optimisers`` (group → state dict), ``history``;
* ``config``: the run's settings as a JSON-safe dict (tuples as lists);
* ``rng``: the generators' states as ``uint8`` tensors;
* ``format`` (:data:`CHECKPOINT_FORMAT`), ``scmarl_version`` and ``config_sha256``
  (:func:`config_hash` of ``config``).

:func:`load_checkpoint` reads it with :func:`scmarl.io.load_plain`, i.e.
``torch.load(weights_only=True)``: torch's restricted unpickler, which builds tensors and plain
containers only and refuses every other global, so a
file carrying a malicious pickle (an object whose ``__reduce__`` calls ``os.system``, say) is
refused before anything of it runs. Then it checks what the file says about itself:

* a ``format`` newer than this scmarl's is an error (update scmarl);
* a ``config_sha256`` that does not match the stored config is an error (the file was edited
  or damaged);
* another ``scmarl_version`` is a :class:`CheckpointVersionWarning`: the layout is the same,
  the numbers computed with it may not be.

Checkpoints of scmarl 0.1.0 (no ``format`` key) hold the same plain types and load as they are.
A file that holds other objects (one you wrote yourself with a pickled object in it) is refused
with the command that converts it, *if you trust it*::

    python -m scmarl.training.checkpoint convert RUN/checkpoints/last.pt --trust

Examples:
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "last.pt"
    >>> save_checkpoint(path, update=1, config={"lr": 1e-5, "hidden": (8, 8)}, agents={},
    ...                 optimisers={}, rng={}, history=[])
    >>> ckpt = load_checkpoint(path)
    >>> ckpt["config"]["hidden"], ckpt["format"]
    ([8, 8], 2)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

import scmarl
from scmarl.io import (  # json_safe: re-exported, it used to live here
    PlainLoadError,
    atomic_write,
    json_safe,
    load_plain,
)

if TYPE_CHECKING:
    from torchrl.envs import TransformedEnv

#: Keys every checkpoint of the trainer holds.
CHECKPOINT_KEYS = ("update", "config", "agents", "optimisers", "rng", "history")
#: Layout version written by :func:`save_checkpoint` (1: scmarl 0.1.0, without this key).
CHECKPOINT_FORMAT = 2
#: Keys :func:`save_checkpoint` adds to every checkpoint.
FORMAT_KEY, VERSION_KEY, HASH_KEY = "format", "scmarl_version", "config_sha256"
#: Key of the SHA-256 of the whole training state (:func:`state_hash`: every key but these
#: header keys), written since the second architecture step and checked on load when present.
STATE_HASH_KEY = "state_sha256"
HEADER_KEYS = (FORMAT_KEY, VERSION_KEY, HASH_KEY, STATE_HASH_KEY)


class CheckpointVersionWarning(UserWarning):
    """A checkpoint written by another scmarl version (same layout; results may differ)."""


def config_hash(config: Mapping[str, Any]) -> str:
    """SHA-256 of a config dict's canonical JSON (sorted keys, tuples as lists).

    Examples:
        >>> config_hash({"a": (1, 2), "b": 0.5}) == config_hash({"b": 0.5, "a": [1, 2]})
        True
    """
    text = json.dumps(json_safe(dict(config)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def state_hash(state: Mapping[str, Any]) -> str:
    """SHA-256 of a checkpoint's training state: every entry but :data:`HEADER_KEYS`, tensors by
    dtype, shape and bytes, containers in order (dicts by sorted key), other values as JSON.

    Examples:
        >>> a = {"update": 2, "agents": {"w": torch.ones(2)}, "history": [{"r": 1.5}]}
        >>> b = {"history": [{"r": 1.5}], "agents": {"w": torch.ones(2)}, "update": 2}
        >>> state_hash(a) == state_hash(b), state_hash(a) == state_hash({**a, "update": 3})
        (True, False)
    """
    digest = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous()
            digest.update(f"T{t.dtype}{tuple(t.shape)}:".encode())
            digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        elif isinstance(x, Mapping):
            digest.update(b"{")
            for k in sorted(x, key=str):
                digest.update(json.dumps(str(k)).encode())
                feed(x[k])
            digest.update(b"}")
        elif isinstance(x, list | tuple):
            digest.update(b"[")
            for v in x:
                feed(v)
            digest.update(b"]")
        else:
            try:
                digest.update(("V" + json.dumps(x)).encode())
            except TypeError:
                digest.update(("R" + repr(x)).encode())

    feed({k: v for k, v in state.items() if k not in HEADER_KEYS})
    return digest.hexdigest()


def save_checkpoint(path: str | Path, **state: Any) -> None:
    """``torch.save`` ``state`` to ``path`` atomically, in the safe layout (module docstring).

    ``state["config"]`` (if given) is stored JSON-safe with its hash; the format and the scmarl
    version are added.
    """
    if "config" in state:
        state["config"] = json_safe(state["config"])
        state[HASH_KEY] = config_hash(state["config"])
    state[FORMAT_KEY] = CHECKPOINT_FORMAT
    state[VERSION_KEY] = scmarl.__version__
    state[STATE_HASH_KEY] = state_hash(state)
    atomic_write(path, lambda p: torch.save(state, p))


def load_checkpoint(
    path: str | Path,
    map_location: str | torch.device | None = None,
    required: tuple[str, ...] = CHECKPOINT_KEYS,
) -> dict[str, Any]:
    """Load a checkpoint of :func:`save_checkpoint` without running any code in it.

    Args:
        path: the checkpoint file.
        map_location: passed to ``torch.load``.
        required: keys the checkpoint must hold.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is damaged, holds objects other than tensors and plain data
            (refused unread, with how to convert a trusted file), was written by a newer
            scmarl, or its config does not match its recorded hash; the message names the file.

    Warns:
        CheckpointVersionWarning: it was written by another scmarl version.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint {path}")
    try:
        ckpt = load_plain(path, map_location=map_location)
    except PlainLoadError as err:
        if err.holds_objects:
            raise ValueError(
                f"{path} holds objects other than tensors and plain data, which loading could "
                f"run as code ({err.detail}); it was refused unread. If you wrote this file "
                f"yourself and trust it, convert it with: python -m scmarl.training.checkpoint "
                f"convert {path} --trust"
            ) from None
        raise ValueError(
            f"{path} is not a readable checkpoint ({err.detail}); the file is damaged or "
            "incomplete: delete it to train the run again from the start"
        ) from None
    missing = [k for k in required if not isinstance(ckpt, dict) or k not in ckpt]
    if missing:
        raise ValueError(f"{path} is not a scmarl training checkpoint (no {', '.join(missing)})")
    _check_header(ckpt, path)
    if STATE_HASH_KEY in ckpt and state_hash(ckpt) != ckpt[STATE_HASH_KEY]:
        raise ValueError(
            f"{path} was edited or damaged: its training state (update, history, weights, "
            "optimisers or generators) does not match its hash; train the run again from the "
            "start, or restore the file"
        )
    return ckpt


def checkpoint_rng_state(env: TransformedEnv, mb_gen: torch.Generator) -> dict:
    """The generator states a checkpoint stores under ``rng``: torch, the env's, the minibatch
    generator's (and CUDA's where there is one)."""
    state = {
        "torch": torch.get_rng_state(),
        "env": env.base_env.get_rng_state(),
        "minibatch": mb_gen.get_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng_state(state: dict, env: TransformedEnv, mb_gen: torch.Generator) -> None:
    """Restore the generators from a checkpoint's ``rng`` (:func:`checkpoint_rng_state`)."""
    torch.set_rng_state(state["torch"])
    env.base_env.set_rng_state(state["env"])
    mb_gen.set_state(state["minibatch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _check_header(ckpt: dict[str, Any], path: Path) -> None:
    fmt = ckpt.get(FORMAT_KEY, 1)
    if not isinstance(fmt, int) or fmt > CHECKPOINT_FORMAT:
        raise ValueError(
            f"{path} has checkpoint format {fmt!r} (scmarl {ckpt.get(VERSION_KEY, '?')}); this "
            f"scmarl {scmarl.__version__} reads formats up to {CHECKPOINT_FORMAT}: update scmarl"
        )
    if HASH_KEY in ckpt and config_hash(ckpt.get("config", {})) != ckpt[HASH_KEY]:
        raise ValueError(
            f"{path}: its config does not match the hash recorded with it; the file was edited "
            "or damaged, and the agents in it cannot be trusted to be the run's"
        )
    version = ckpt.get(VERSION_KEY)
    if version is not None and version != scmarl.__version__:
        warnings.warn(
            f"{path} was written by scmarl {version}, this is {scmarl.__version__}: it loads, "
            "but results computed with it may differ from the ones recorded with it",
            CheckpointVersionWarning,
            stacklevel=3,
        )


def _plain(value: Any) -> Any:
    """Tensors and plain containers only (numpy arrays → tensors, objects → their dict)."""
    import numpy as np

    if isinstance(value, torch.Tensor | str | int | float | bool) or value is None:
        return value
    if isinstance(value, np.ndarray | np.generic):
        return torch.as_tensor(np.asarray(value))
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_plain(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        import dataclasses

        return _plain(dataclasses.asdict(value))
    raise TypeError(f"cannot store a {type(value).__name__} in a safe checkpoint")


def convert_checkpoint(path: str | Path, out: str | Path | None = None) -> Path:
    """Rewrite a TRUSTED checkpoint in the safe layout (loads it with ``weights_only=False``).

    Only for a file you wrote yourself: unpickling it runs whatever code it holds.

    Args:
        path: the checkpoint to convert.
        out: where to write the converted one (default: ``path`` itself, the original kept as
            ``path`` + ``.orig``).

    Returns:
        The converted file.
    """
    path = Path(path)
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict):
        raise ValueError(f"{path} does not hold a dict of checkpoint entries")
    state = {k: _plain(v) for k, v in ckpt.items() if k not in (FORMAT_KEY, VERSION_KEY, HASH_KEY)}
    target = Path(out) if out is not None else path
    if target == path:
        os.replace(path, path.with_name(path.name + ".orig"))
    save_checkpoint(target, **state)
    return target


def main(argv: list[str] | None = None) -> int:
    """``python -m scmarl.training.checkpoint convert PATH --trust [--out FILE]``."""
    p = argparse.ArgumentParser(prog="python -m scmarl.training.checkpoint")
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("convert", help="rewrite a trusted checkpoint in the safe layout")
    c.add_argument("path", type=Path)
    c.add_argument("--out", type=Path, default=None)
    c.add_argument(
        "--trust",
        action="store_true",
        help="confirm that you trust the file: converting it unpickles it, which can run code",
    )
    args = p.parse_args(argv)
    if not args.trust:
        p.error("converting unpickles the file, which can run code in it: add --trust if you do")
    target = convert_checkpoint(args.path, args.out)
    load_checkpoint(target, required=())
    print(f"converted {args.path} → {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
