"""Typed configuration: frozen dataclasses, loaded from TOML, printed as TOML.

One file configures every stage, one table per stage (``[input]``, ``[fuse]``, ``[estimate]``,
``[sim]``).
Unknown keys, wrong types and numbers out of range are rejected with a
:class:`~uwfuse.errors.ConfigError` that names the key. Every number must be finite; each
config class declares the valid interval of its numbers in a ``RANGES`` class attribute
(``{"key": "[0, 1)"}``; for an array, one interval for every element or one per element),
checked where the TOML is parsed. Defaults equal the paper's values.
"""

from __future__ import annotations

import dataclasses
import logging
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from uwfuse.config_schema import check_numbers, ranges
from uwfuse.errors import ConfigError

T = TypeVar("T")

#: keys (and tables) that are no longer settings → what holds the value now
REMOVED = {
    "estimate.sonar.corners": "uwfuse.estimate.sonar.CORNERS",
    "estimate.sonar.flow": "uwfuse.estimate.sonar.FLOW",
    "estimate.sonar.ransac_iterations": "uwfuse.estimate.sonar.RANSAC_ITERATIONS",
    "estimate.sonar.seed": "uwfuse.estimate.sonar.RANSAC_SEED",
    "estimate.sonar.flatfield_sigma_px": "uwfuse.estimate.sonar_image.FLATFIELD_SIGMA_PX",
    "estimate.sonar.max_image_px": "uwfuse.estimate.sonar_image.MAX_IMAGE_PX",
    "estimate.sonar.border_margin_px": "uwfuse.estimate.sonar_image.BORDER_MARGIN_PX",
    "estimate.sonar.auto_tilt_deg": "uwfuse.estimate.sonar_image.AUTO_TILT_DEG",
    "estimate.sonar.leading_edge_fraction": "uwfuse.estimate.sonar_image.LEADING_EDGE_FRACTION",
    "estimate.sonar.resolution_m": "the median range-bin spacing",
    "estimate.sonar.aid_window_pairs": "uwfuse.estimate.camera_aid_pass.AID_WINDOW_PAIRS",
    "estimate.sonar.clahe_clip": "off (its fixed tiles pull the tracking toward zero motion)",
    "estimate.sonar.gaussian_sigma_px": "off (a blur makes LK under-read the shift)",
    "estimate.camera.corners": "uwfuse.estimate.camera.CORNERS",
    "estimate.camera.flow": "uwfuse.estimate.camera.FLOW",
    "estimate.camera.redetect_below": "uwfuse.estimate.camera.REDETECT_BELOW",
    "estimate.camera.ransac_confidence": "uwfuse.estimate.camera.RANSAC_CONFIDENCE",
    "estimate.camera.method": "OpenCV's USAC_ACCURATE",
    "estimate.camera.planar_check": "always on",
    "estimate.camera.planar_ratio": "uwfuse.estimate.camera.PLANAR_RATIO",
    "estimate.camera.rotation_given_direction": "always on",
    "estimate.camera.direction_baseline_frames": "uwfuse.estimate.camera.DIRECTION_BASELINE_S",
    "estimate.camera.max_depth_baselines": "uwfuse.estimate.camera.MAX_DEPTH_BASELINES",
    "estimate.camera.min_parallax_px": "uwfuse.estimate.camera.MIN_PARALLAX_PX",
    "sim.world.grid_res_m": "uwfuse.sim.world.GRID_RES_M",
    "sim.world.margin_m": "uwfuse.sim.world.MARGIN_M",
    "sim.camera.raycast_step": "uwfuse.sim.camera.RAYCAST_STEP",
    "sim.sonar.samples_per_m": "uwfuse.sim.sonar.SAMPLES_PER_M",
    "sim.sonar.beam_supersample": "uwfuse.sim.sonar.BEAM_SUPERSAMPLE",
}


def _check_value(name: str, value: Any, tp: Any) -> Any:
    """Coerce/validate one TOML value against a dataclass field type."""
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{name}' must be a table, got {type(value).__name__}")
        return from_mapping(tp, value, prefix=name)
    if origin in (types.UnionType, typing.Union):
        return _check_union(name, value, typing.get_args(tp))
    if origin is tuple:
        return _check_tuple(name, value, typing.get_args(tp))
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"config key '{name}' must be one of {list(allowed)}, got {value!r}")
        return value
    return _check_scalar(name, value, tp)


def _check_union(name: str, value: Any, args: tuple[Any, ...]) -> Any:
    """``value`` as the first member of the union ``args`` it fits (None for an optional)."""
    if value is None and type(None) in args:
        return None
    errors = []
    for a in args:
        if a is type(None):
            continue
        try:
            return _check_value(name, value, a)
        except ConfigError as e:  # try the next member of the union
            errors.append(str(e))
    raise ConfigError(errors[0] if errors else f"config key '{name}': bad value {value!r}")


def _check_tuple(name: str, value: Any, args: tuple[Any, ...]) -> tuple:
    """``value`` (a TOML array) as a tuple of element types ``args`` (``(T, ...)``: any length)."""
    if not isinstance(value, list | tuple):
        raise ConfigError(f"config key '{name}' must be an array, got {type(value).__name__}")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_check_value(f"{name}[{i}]", v, args[0]) for i, v in enumerate(value))
    if len(args) != len(value):
        raise ConfigError(f"config key '{name}' must have {len(args)} elements, got {len(value)}")
    return tuple(
        _check_value(f"{name}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args, strict=True))
    )


def _check_scalar(name: str, value: Any, tp: Any) -> Any:
    """``value`` as a float, int, bool or str (an int is a float too; a bool is neither)."""
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"config key '{name}' must be a number, got {type(value).__name__}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{name}' must be an integer, got {type(value).__name__}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{name}' must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{name}' must be a string, got {type(value).__name__}")
        return value
    raise ConfigError(f"config key '{name}': unsupported type {tp!r}")  # pragma: no cover


def from_mapping(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, starting from its defaults.

    Raises :class:`ConfigError` naming the first unknown key or badly typed value.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    valid = ranges(cls)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            if full in REMOVED:
                raise ConfigError(f"config key '{full}' is no longer a setting: {REMOVED[full]}")
            raise ConfigError(f"unknown config key '{full}' (known: {', '.join(sorted(fields))})")
        kwargs[key] = _check_value(full, value, hints[key])
        check_numbers(full, kwargs[key], valid.get(key))
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config table '{prefix or 'top'}': {e}") from None
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate()
    return obj


def to_mapping(obj: Any) -> dict[str, Any]:
    """Dataclass → plain dict fit for TOML (tuples become lists, None is dropped)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_mapping(v)
        elif v is None:
            continue
        elif isinstance(v, tuple):
            out[f.name] = [list(x) if isinstance(x, tuple) else x for x in v]
        else:
            out[f.name] = v
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file into a dict; a missing or malformed file is a ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: config file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the config file: {e.strerror}") from None


def _stage_configs() -> dict[str, type]:
    from uwfuse.estimate.config import EstimateConfig
    from uwfuse.fuse.config import FuseConfig
    from uwfuse.io.config import InputConfig
    from uwfuse.sim.config import SimConfig

    return {"input": InputConfig, "fuse": FuseConfig, "estimate": EstimateConfig, "sim": SimConfig}


def _move_renamed(data: dict[str, Any], where: str) -> dict[str, Any]:
    """``data`` with the ``[estimate]`` keys that moved to ``[input]`` moved there, each
    reported (logged warning naming old → new key); the same key in both is a ConfigError."""
    from uwfuse.io.config import MOVED_FROM_ESTIMATE

    est, inp = data.get("estimate"), data.get("input", {})
    if not isinstance(est, dict) or not isinstance(inp, dict):
        return data
    if "input" in est:
        raise ConfigError(f"{where}unknown config key 'estimate.input' (use the [input] table)")
    moved = [k for k in est if k in MOVED_FROM_ESTIMATE]
    if not moved:
        return data
    est, inp = dict(est), dict(inp)
    for k in moved:
        if k in inp:
            raise ConfigError(
                f"{where}config key 'estimate.{k}' is renamed 'input.{k}' and both are set"
            )
        logging.getLogger("uwfuse").warning(
            "%sconfig key 'estimate.%s' is renamed 'input.%s'; reading it as that", where, k, k
        )
        inp[k] = est.pop(k)
    return {**data, "estimate": est, "input": inp}


def load_config(path: str | Path | None) -> dict[str, Any]:
    """Load every stage's config from one TOML file (or defaults when ``path`` is None).

    Returns ``{"input": InputConfig, "fuse": FuseConfig, "estimate": EstimateConfig,
    "sim": SimConfig}``; the estimate config carries the same ``InputConfig`` (its readers
    use it). Unknown top-level tables are rejected; ``[estimate]`` keys that moved to
    ``[input]`` are read there with a warning.
    """
    stages = _stage_configs()
    data = read_toml(path) if path is not None else {}
    where = f"{path}: " if path is not None else ""
    out: dict[str, Any] = {}
    for key in data:
        if key not in stages:
            raise ConfigError(
                f"{where}unknown config table '{key}' (known: {', '.join(sorted(stages))})"
            )
    data = _move_renamed(data, where)
    for name, cls in stages.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{where}config key '{name}' must be a table")
        try:
            out[name] = from_mapping(cls, table, prefix=name)
        except ConfigError as e:
            raise ConfigError(f"{where}{e}") from None
    out["estimate"] = dataclasses.replace(out["estimate"], input=out["input"])
    fuse = data.get("fuse", {})
    if "noise" in fuse and "noise_table" not in fuse:  # a table given is the table used
        out["fuse"] = dataclasses.replace(out["fuse"], noise_table="config")
    return out


def stage_config(path: str | Path | None, stage: str) -> Any:
    """The config of one table (``"input"``, ``"fuse"``, ``"estimate"`` or ``"sim"``) from a
    TOML file."""
    return load_config(path)[stage]
