"""Command-line flags generated from dataclasses, with the standard library only.

Every field of a settings dataclass becomes one ``argparse`` flag: the field name with dashes
(``num_envs`` → ``--num-envs``), the type read from the annotation, the help from the field's
docstring (or the class docstring's ``Attributes:`` section) and the default from the dataclass.
Nested dataclass fields whose own fields are plain values become dotted flags
(``SeasonConfig.ekf.q`` → ``--ekf.q``). Flags that are not given are absent from the parsed
namespace (``argparse.SUPPRESS``), so :func:`given_values` returns exactly what the user typed and
callers can layer defaults < profile < JSON file < flags.

Types understood (:func:`converter`): ``int``, ``float`` (finite: ``nan`` and ``inf`` are
refused, :func:`finite_float`), ``str``, ``bool`` (``--x`` /
``--no-x``), ``X | None`` (the word ``none`` gives ``None``), ``tuple[int, ...]`` /
``list[int]`` (several values: ``--hidden 64 64``), ``tuple[int, int]`` (exactly two values) and
``dict[str, Any]`` (a JSON object). Other fields are skipped by :func:`dataclass_flag_specs`.

This module imports nothing heavy: ``scmarl --help`` builds every parser from it without torch,
from the settings classes themselves (:mod:`scmarl.settings`, which import no torch either).

Examples:
    >>> import argparse
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Demo:
    ...     lr: float = 1e-3
    ...     '''Learning rate.'''
    ...     clip: float | None = None
    ...     '''Gradient clipping (``None``: off).'''
    ...     hidden: tuple[int, ...] = (64, 64)
    ...     '''Hidden layers.'''
    >>> specs = dataclass_flag_specs(Demo)
    >>> [(s.name, s.type, s.default) for s in specs[:2]]
    [('lr', 'float', 0.001), ('clip', 'float | None', None)]
    >>> p = argparse.ArgumentParser()
    >>> _ = add_flags(p, specs)
    >>> given_values(p.parse_args(["--clip", "none", "--hidden", "32", "16"]), specs)
    {'clip': None, 'hidden': (32, 16)}
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Words read as ``None`` by the flags of optional fields (case-insensitive).
NONE_WORDS = ("none", "null")
#: Separator of a nested field's name: ``ekf.q`` is field ``q`` of field ``ekf``.
NESTED_SEPARATOR = "."
#: Base types a flag can parse, by their annotation name.
_BASE_TYPES: dict[str, type] = {"int": int, "float": float, "str": str, "bool": bool}
_OPTIONAL = re.compile(r"^(?:(?P<a>.+?)\s*\|\s*None|None\s*\|\s*(?P<b>.+)|Optional\[(?P<c>.+)\])$")
_TUPLE = re.compile(r"^(?:tuple|list|Tuple|List)\[(?P<args>.+)\]$")
_DICT = re.compile(r"^(?:dict|Dict|Mapping)\[.+\]$")
_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]+\.)?(?P<name>[^`]+?)`")
_LITERAL = re.compile(r"``(?P<text>.+?)``")


@dataclass(frozen=True)
class FlagSpec:
    """One flag of a dataclass field.

    Attributes:
        name: the field name; nested fields are dotted (``"ekf.q"``).
        type: the field's annotation as written (``"int | None"``).
        default: the field's default (``default_factory`` called).
        help: the field's documentation, one paragraph, reST markup removed.
    """

    name: str
    type: str
    default: Any
    help: str

    @property
    def option(self) -> str:
        """The flag: ``--`` and the name with dashes (``--num-envs``, ``--ekf.head-floor``)."""
        return "--" + self.name.replace("_", "-")


# ----------------------------------------------------------------------------- documentation
def clean_doc(text: str) -> str:
    """One paragraph of plain text: whitespace collapsed, ``literals`` and :role:`names` unwrapped.

    Examples:
        >>> clean_doc('One of :data:`SCHEDULES`:  ``"tensorforce"``\\n   or ``"x"``.')
        'One of SCHEDULES: "tensorforce" or "x".'
    """
    text = _ROLE.sub(lambda m: m["name"], text)
    text = _LITERAL.sub(lambda m: m["text"], text)
    return " ".join(text.split())


def _attributes_section(doc: str | None) -> dict[str, str]:
    """``name: text`` entries of a Google-style ``Attributes:`` section."""
    out: dict[str, str] = {}
    if not doc:
        return out
    lines = doc.expandtabs().splitlines()
    starts = [i for i, line in enumerate(lines) if line.strip() == "Attributes:"]
    if not starts:
        return out
    base = len(lines[starts[0]]) - len(lines[starts[0]].lstrip())
    entry_indent, name = None, None
    for line in lines[starts[0] + 1 :]:
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        if indent <= base:
            break
        if entry_indent is None:
            entry_indent = indent
        if indent == entry_indent:
            head, sep, rest = line.strip().partition(":")
            if not sep:
                break
            name = head.split(" (")[0].strip()
            out[name] = rest.strip()
        elif name is not None:
            out[name] += " " + line.strip()
    return out


def _attribute_docstrings(cls: type) -> dict[str, str]:
    """Docstrings written under the fields of ``cls`` (string literals after an annotation)."""
    module = sys.modules.get(cls.__module__)
    path = getattr(module, "__file__", None)
    if not path or not path.endswith(".py"):
        return {}
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError):
        return {}
    out: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and node.name == cls.__name__:
            body = node.body
            for a, b in zip(body, body[1:], strict=False):
                if (
                    isinstance(a, ast.AnnAssign)
                    and isinstance(a.target, ast.Name)
                    and isinstance(b, ast.Expr)
                    and isinstance(b.value, ast.Constant)
                    and isinstance(b.value.value, str)
                ):
                    out[a.target.id] = b.value.value
            break
    return out


def field_docs(cls: type) -> dict[str, str]:
    """Field name → cleaned documentation: the field's own docstring, else its entry in the
    class docstring's ``Attributes:`` section."""
    docs = _attributes_section(cls.__doc__)
    docs.update(_attribute_docstrings(cls))
    return {k: clean_doc(v) for k, v in docs.items()}


# ----------------------------------------------------------------------------- specs
def annotation_text(tp: Any) -> str:
    """A field annotation as text, whitespace normalised (``"int | None"``)."""
    text = tp if isinstance(tp, str) else getattr(tp, "__name__", None) or repr(tp)
    return " ".join(str(text).replace("typing.", "").split())


def field_default(f: dataclasses.Field) -> Any:
    """The default of a dataclass field (``default_factory`` called), or ``MISSING``."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _nested_class(cls: type, f: dataclasses.Field, default: Any) -> type | None:
    """The dataclass type of a field holding a dataclass (or ``Optional`` of one), else None."""
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return type(default)
    import typing

    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that does not evaluate: not a nested dataclass
        return None
    tp = hints.get(f.name)
    for arg in (tp, *getattr(tp, "__args__", ())):
        if isinstance(arg, type) and dataclasses.is_dataclass(arg):
            return arg
    return None


def dataclass_flag_specs(
    cls: type, *, nested: bool = True, skip: Iterable[str] = (), prefix: str = ""
) -> list[FlagSpec]:
    """The flags of every field of ``cls`` whose type :func:`converter` understands.

    Args:
        cls: a dataclass.
        nested: expand fields holding a dataclass of plain fields into dotted flags
            (``ekf.q``); a field whose dataclass has other fields is skipped.
        skip: field names to leave out.
        prefix: prepended to every name (used for nested fields).

    Returns:
        One :class:`FlagSpec` per field, in field order (see :func:`skipped_fields` for the rest).
    """
    docs = field_docs(cls)
    out: list[FlagSpec] = []
    skip = set(skip)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init:
            continue
        tp = annotation_text(f.type)
        default = field_default(f)
        if converter(tp) is not None:
            out.append(FlagSpec(prefix + f.name, tp, default, docs.get(f.name, "")))
            continue
        if not nested:
            continue
        sub = _nested_class(cls, f, default)
        if sub is None:
            continue
        inner = dataclass_flag_specs(sub, nested=False, prefix=f"{prefix}{f.name}.")
        n_fields = len([g for g in dataclasses.fields(sub) if g.init])
        if len(inner) == n_fields:  # every field plain: expose them all
            if dataclasses.is_dataclass(default) and not isinstance(default, type):
                values = {g.name: getattr(default, g.name) for g in dataclasses.fields(sub)}
                inner = [
                    dataclasses.replace(s, default=values[s.name.rsplit(".", 1)[1]]) for s in inner
                ]
            out.extend(inner)
    return out


def skipped_fields(cls: type, specs: Sequence[FlagSpec]) -> list[str]:
    """Fields of ``cls`` that ``specs`` (from :func:`dataclass_flag_specs`) do not cover."""
    covered = {s.name.split(NESTED_SEPARATOR)[0] for s in specs}
    return [f.name for f in dataclasses.fields(cls) if f.init and f.name not in covered]


# ----------------------------------------------------------------------------- parsing
def _named(func: Callable[[str], Any], name: str) -> Callable[[str], Any]:
    func.__name__ = name  # argparse names it in "invalid NAME value: ..."
    return func


def _optional(base: Callable[[str], Any], name: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        if text.strip().lower() in NONE_WORDS:
            return None
        return base(text)

    return _named(parse, f"{name} (or none)")


def finite_float(text: str) -> float:
    """The value of a ``float`` flag: a finite number (NaN and ±inf are never a setting).

    Examples:
        >>> finite_float("1e-3")
        0.001
        >>> finite_float("nan")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be a finite number, got 'nan'
    """
    value = float(text)  # ValueError: argparse's "invalid float value"
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


#: Parsers of one token of the base types (``bool`` flags are switches).
_TOKEN_PARSERS: dict[str, Callable[[str], Any]] = {"int": int, "float": finite_float, "str": str}


def _json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not a JSON object: {text!r} ({err})") from None
    except RecursionError:  # nested deeper than the decoder's recursion limit
        raise argparse.ArgumentTypeError(
            f"not a JSON object: {text[:40]!r}... nests too deeply"
        ) from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"not a JSON object: {text!r}")
    return value


@dataclass(frozen=True)
class Converter:
    """How one annotation is read from the command line.

    Attributes:
        parse: text → value of one token (``None`` for ``bool``: a ``--x/--no-x`` pair).
        nargs: argparse ``nargs`` (``None``: one token).
        sequence: the field holds a tuple (several tokens are collected into one).
        metavar: shown in ``--help``.
    """

    parse: Callable[[str], Any] | None
    nargs: int | str | None = None
    sequence: bool = False
    metavar: str | None = None


def converter(type_text: str) -> Converter | None:
    """The :class:`Converter` of an annotation, or ``None`` when flags cannot express it.

    Examples:
        >>> converter("int | None").parse("none") is None, converter("int | None").parse("3")
        (True, 3)
        >>> converter("tuple[int, int]").nargs, converter("tuple[int, ...]").nargs
        (2, '+')
        >>> converter("CropSchedule") is None
        True
    """
    text = annotation_text(type_text)
    m = _OPTIONAL.match(text)
    if m:
        inner = converter(m["a"] or m["b"] or m["c"])
        if inner is None or inner.parse is None or inner.nargs is not None:
            return None  # optional bools / tuples: not expressible as one flag
        return Converter(
            _optional(inner.parse, inner.metavar or "value"), metavar=f"{inner.metavar}|none"
        )
    if text == "bool":
        return Converter(None)
    if text in _BASE_TYPES:
        base = _TOKEN_PARSERS[text]
        return Converter(_named(lambda s, b=base: b(s), text), metavar=text.upper())
    m = _TUPLE.match(text)
    if m:
        args = [a.strip() for a in m["args"].split(",")]
        if len(args) == 2 and args[1] == "...":
            args = args[:1]
            nargs: int | str = "+"
        elif text.startswith(("list", "List")) and len(args) == 1:
            nargs = "+"
        else:
            nargs = len(args)
        if len(set(args)) != 1 or args[0] not in ("int", "float", "str"):
            return None
        base = _TOKEN_PARSERS[args[0]]
        return Converter(
            _named(lambda s, b=base: b(s), args[0]),
            nargs=nargs,
            sequence=True,
            metavar=args[0].upper(),
        )
    if _DICT.match(text):
        return Converter(_named(_json_object, "JSON object"), metavar="JSON")
    return None


def format_default(value: Any) -> str:
    """A default as the flag's help shows it (``none``, ``true``, ``64 64``, JSON objects).

    Examples:
        >>> format_default(None), format_default(False), format_default((5, 15)), format_default({})
        ('none', 'false', '5 15', '{}')
    """
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return " ".join(format_default(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def add_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    specs: Sequence[FlagSpec],
    *,
    aliases: Mapping[str, Sequence[str]] | None = None,
    types: Mapping[str, Callable[[str], Any]] | None = None,
    choices: Mapping[str, Sequence[Any]] | None = None,
    shown_defaults: Mapping[str, str] | None = None,
    metavars: Mapping[str, str] | None = None,
    skip: Iterable[str] = (),
) -> list[FlagSpec]:
    """Add one flag per spec to ``parser`` (default ``argparse.SUPPRESS``: absent unless given).

    Args:
        parser: a parser or argument group.
        specs: the fields.
        aliases: field → further option strings (``{"num_envs": ["--envs"]}``).
        types: field → parser of one token, replacing the annotation's (e.g. ``MM-DD`` dates).
        choices: field → allowed values.
        shown_defaults: field → the default as the help should state it.
        metavars: field → metavar.
        skip: fields to leave out.

    Returns:
        The specs that were added.
    """
    aliases, types, choices = aliases or {}, types or {}, choices or {}
    shown_defaults, metavars, skip = shown_defaults or {}, metavars or {}, set(skip)
    added = []
    for spec in specs:
        if spec.name in skip:
            continue
        conv = converter(spec.type)
        if conv is None:
            raise ValueError(f"field {spec.name!r} of type {spec.type!r} has no flag form")
        shown = shown_defaults.get(spec.name, format_default(spec.default))
        text = (spec.help + " " if spec.help else "") + f"(default: {shown})"
        kwargs: dict[str, Any] = {
            "dest": spec.name,
            "default": argparse.SUPPRESS,
            "help": text.replace("%", "%%"),
        }
        options = [spec.option, *aliases.get(spec.name, ())]
        if conv.parse is None:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["type"] = types.get(spec.name, conv.parse)
            if conv.nargs is not None and spec.name not in types:
                kwargs["nargs"] = conv.nargs
            if spec.name in choices:
                kwargs["choices"] = list(choices[spec.name])
                shown_choices = ",".join(format_default(c) for c in choices[spec.name])
                kwargs["metavar"] = metavars.get(spec.name, "{" + shown_choices + "}")
            else:
                kwargs["metavar"] = metavars.get(spec.name, conv.metavar)
        parser.add_argument(*options, **kwargs)
        added.append(spec)
    return added


def given_values(args: argparse.Namespace, specs: Sequence[FlagSpec]) -> dict[str, Any]:
    """The values of the flags of ``specs`` that were given, by field name (tuples as tuples)."""
    out = {}
    for spec in specs:
        if hasattr(args, spec.name):
            value = getattr(args, spec.name)
            conv = converter(spec.type)
            if conv is not None and conv.sequence and isinstance(value, list):
                value = tuple(value) if spec.type.startswith(("tuple", "Tuple")) else list(value)
            out[spec.name] = value
    return out


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted names → nested dicts: ``{"ekf.q": 1, "n_days": 2}`` → ``{"ekf": {"q": 1}, ...}``.

    Examples:
        >>> nest({"ekf.q": 1.0, "ekf.r": 2.0, "n_days": 3})
        {'ekf': {'q': 1.0, 'r': 2.0}, 'n_days': 3}
    """
    out: dict[str, Any] = {}
    for name, value in values.items():
        head, sep, rest = name.partition(NESTED_SEPARATOR)
        if sep:
            out.setdefault(head, {})[rest] = value
        else:
            out[name] = value
    return out


def build_nested(cls: type, values: Mapping[str, Any], base: Any = None) -> Any:
    """``base`` (default ``cls()``) with the given field values, nested dataclass fields from
    their dotted values: a nested field still at its class's defaults (or ``None``) is built
    from the given values alone, otherwise the given values replace those of the current one.

    Examples:
        >>> from dataclasses import dataclass, field
        >>> @dataclass
        ... class Inner:
        ...     a: int = 1
        ...     b: int = 2
        >>> @dataclass
        ... class Outer:
        ...     n: int = 0
        ...     inner: Inner = field(default_factory=Inner)
        >>> build_nested(Outer, {"n": 3, "inner.b": 5})
        Outer(n=3, inner=Inner(a=1, b=5))

    Raises:
        ValueError: what the dataclasses' validation raises, or an unknown field.
    """
    base = cls() if base is None else base
    changes: dict[str, Any] = {}
    names = {f.name: f for f in dataclasses.fields(cls)}
    for name, value in nest(values).items():
        if name not in names:
            raise ValueError(f"{cls.__name__} has no field {name!r}")
        if isinstance(value, dict) and not _is_dict_field(names[name]):
            current = getattr(base, name)
            sub = type(current) if current is not None else _nested_class(cls, names[name], None)
            if sub is None:
                raise ValueError(f"{cls.__name__}.{name} is not a nested dataclass")
            if current is None or current == sub():
                # From the class defaults: a dataclass that resolves a default from another
                # field (SolverConfig's time_stepping from steps_per_day) resolves it again.
                value = sub(**value)
            else:
                value = dataclasses.replace(current, **value)
        changes[name] = value
    return dataclasses.replace(base, **changes)


def _is_dict_field(f: dataclasses.Field) -> bool:
    return bool(_DICT.match(annotation_text(f.type)))
