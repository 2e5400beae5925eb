"""The config reference: each key's meaning (its ``#:`` comment in the config class), type,
default, unit and valid range, as commented TOML (``--show-config``) or as the Markdown of
docs/config.md (``python -m uwfuse.config_doc > docs/config.md``)."""

from __future__ import annotations

import dataclasses
import inspect
import io
import textwrap
import tokenize
import types
import typing
from typing import Any

from uwfuse.config_schema import ranges

#: unit of a key, from the end of its name
_UNITS = (
    ("_per_100m2", "1/(100 m²)"),
    ("_per_m", "1/m"),
    ("_db_per_m", "dB/m"),
    ("_mps", "m/s"),
    ("_mib", "MiB"),
    ("_hz", "Hz"),
    ("_deg", "°"),
    ("_per_px", "m/px"),
    ("_px", "px"),
    ("_db", "dB"),
    ("_bins", "range bins"),
    ("_pairs", "pairs"),
    ("_s", "s"),
    ("_m", "m"),
)


def _unit(key: str) -> str:
    for end, unit in _UNITS:
        if key.endswith(end):
            return unit
    return ""


@dataclasses.dataclass(frozen=True)
class Key:
    """One config key: where it is, what it means, what it takes."""

    table: str
    name: str
    type: str
    default: Any
    unit: str
    valid: str
    meaning: str
    #: True where the comment above belongs to the key before (a group of keys)
    shares_comment: bool


def comments(cls: type) -> dict[str, tuple[str, bool]]:
    """Field → (its ``#:`` comment block, True if it shares the one of the field above:
    no comment of its own right after a commented field). Empty where the source is
    unavailable."""
    try:
        src = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    names = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, tuple[str, bool]] = {}
    block: list[str] = []
    last = ""
    depth = 0
    line_start = True
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT and tok.string.startswith("#:"):
            block.append(tok.string[2:].strip())
        elif tok.type == tokenize.NL and not block:
            last = ""  # a blank line ends a group
        elif tok.type == tokenize.NAME and line_start and depth == 0 and tok.start[1] == 4:
            if tok.string in names:
                if block:
                    out[tok.string], last = (" ".join(block), False), tok.string
                elif last:
                    out[tok.string] = (out[last][0], True)
            block = []
        elif tok.type == tokenize.OP and tok.string in "([{":
            depth += 1
        elif tok.type == tokenize.OP and tok.string in ")]}":
            depth -= 1
        line_start = tok.type in (tokenize.NEWLINE, tokenize.NL, tokenize.INDENT, tokenize.DEDENT)
    return out


def _type_text(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return "one of " + ", ".join(f'"{a}"' for a in args)
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_type_text(a) for a in args if a is not type(None)) + " (or unset)"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type_text(args[0])}s"
        if len(set(args)) == 1:
            return f"array of {len(args)} {_type_text(args[0])}s"
        return "array"
    return {float: "number", int: "integer", bool: "true/false", str: "string"}.get(tp, str(tp))


def keys(obj: Any, table: str) -> list[Key]:
    """Every key of config ``obj`` (a config dataclass; its values are the defaults shown),
    its nested tables after its own keys."""
    cls = type(obj)
    hints = typing.get_type_hints(cls)
    notes = comments(cls)
    valid = ranges(cls)
    own: list[Key] = []
    nested: list[Key] = []
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            if not (table == "estimate" and f.name == "input"):  # [input] is its own table
                nested += keys(getattr(obj, f.name), f"{table}.{f.name}")
            continue
        text, shared = notes.get(f.name, ("", False))
        spec = valid.get(f.name)
        own.append(
            Key(
                table, f.name, _type_text(hints[f.name]), _plain(getattr(obj, f.name)),
                _unit(f.name), _ranges_text(spec) if spec else "", text, shared,
            )
        )  # fmt: skip
    return own + nested


def _plain(v: Any) -> Any:
    """Tuples (of tuples) as lists, for TOML."""
    return [_plain(x) for x in v] if isinstance(v, tuple) else v


def _toml_value(v: Any) -> str:
    """``v`` (a scalar or a list of them, or of lists) as one line of TOML."""
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    import tomli_w

    return tomli_w.dumps({"v": v}).split("=", 1)[1].strip()


def _ranges_text(spec: tuple) -> str:
    """Intervals of an array's elements, runs of equal ones counted: "[-1, 1] (×3)"."""
    runs: list[list] = []
    for i in spec:
        if runs and runs[-1][0] == i.text:
            runs[-1][1] += 1
        else:
            runs.append([i.text, 1])
    return ", ".join(t if n == 1 else f"{t} (×{n})" for t, n in runs)


def commented_toml(tables: dict[str, Any]) -> str:
    """The configs ``{table: config}`` as TOML, each key's meaning above it and its unit and
    valid range beside it (unset keys commented out)."""
    lines: list[str] = []
    current = None
    for table, cfg in tables.items():
        for k in keys(cfg, table):
            if k.table != current:
                lines += ([""] if lines else []) + [f"[{k.table}]"]
                current = k.table
            if k.meaning and not k.shares_comment:
                lines += ["# " + t for t in textwrap.wrap(k.meaning, 96)]
            note = "; ".join(x for x in (k.unit, k.valid and f"valid {k.valid}") if x)
            if k.default is None:
                kind = k.type.replace(" (or unset)", "")
                lines.append(
                    f"# {k.name} = ...  # unset; " + "; ".join(x for x in (kind, note) if x)
                )
            else:
                lines.append(
                    f"{k.name} = {_toml_value(k.default)}" + (f"  # {note}" if note else "")
                )
    return "\n".join(lines) + "\n"


def markdown() -> str:
    """docs/config.md: one table per config table."""
    from uwfuse.config import _stage_configs

    out = [
        "# Configuration reference",
        "",
        "One TOML file (`--config FILE`) configures every stage, one table per stage. Every key",
        "is optional; an unknown key, a wrong type or a number outside its valid range is an",
        "error naming the key (exit 1). Every number must be finite. Print the effective",
        "configuration, with these comments, by `uwfuse fuse --show-config` (`[fuse]`) and",
        "`uwfuse simulate --show-config` (`[sim]`). This file is generated by",
        "`python -m uwfuse.config_doc > docs/config.md` from the comments of the config classes",
        "(`uwfuse/io/config.py`, `uwfuse/estimate/config.py`, `uwfuse/fuse/config.py`,",
        "`uwfuse/sim/config.py`); a test keeps it up to date.",
    ]
    for name, cls in _stage_configs().items():
        current = None
        for k in keys(cls(), name):
            if k.table != current:
                doc = inspect.getdoc(_class_of(cls, k.table, name)) or ""
                doc = doc.split("\n\n")[0].replace("\n", " ").replace("``", "`")
                out += ["", f"## `[{k.table}]`", "", doc, ""]
                out += [
                    "| key | type | default | unit | valid | meaning |",
                    "|---|---|---|---|---|---|",
                ]
                current = k.table
            default = "unset" if k.default is None else f"`{_toml_value(k.default)}`"
            meaning = "(as above)" if k.shares_comment else k.meaning
            meaning = meaning.replace("|", r"\|").replace("``", "`")
            out.append(f"| `{k.name}` | {k.type} | {default} | {k.unit} | {k.valid} | {meaning} |")
    return "\n".join(out) + "\n"


def _class_of(cls: type, table: str, root: str) -> type:
    hints_cls = cls
    for part in table.split(".")[len(root.split(".")) :]:
        hints_cls = typing.get_type_hints(hints_cls)[part]
    return hints_cls


if __name__ == "__main__":  # pragma: no cover
    print(markdown(), end="")
