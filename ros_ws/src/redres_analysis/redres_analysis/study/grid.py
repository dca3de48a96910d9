"""The study's grid: the grid file (``config/study.yaml``), its expansion into runs and
their validation.

:func:`load_grid` reads the grid file (see there for the format) and :func:`expand` turns
it into :class:`RunSpec` s: every scenario x the product of the axes, plus the variants
(e.g. ``pinv: literal`` for k = 20). :func:`validate_specs` resolves every run's
parameters with :mod:`redres_core.params` before anything runs, so a typo in a parameter
name is an error naming the grid file and the parameter (:class:`GridError`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import yaml

from redres_core.errors import RedresError

DEFAULT_GRID = "config/study.yaml"
GRID_KEYS = frozenset({"name", "description", "scenarios", "axes", "set", "variants"})
VARIANT_KEYS = frozenset({"name", "axes", "set", "scenarios"})
BASE_VARIANT = "base"


def repo_root() -> Path:
    """The repository root (``ros_ws/src/redres_analysis/redres_analysis/study/`` -> 5 up)."""
    return Path(__file__).resolve().parents[5]


def default_grid_path() -> Path:
    """``config/study.yaml`` of the current directory if it exists, else the repo's."""
    here = Path(DEFAULT_GRID)
    return here if here.exists() else repo_root() / DEFAULT_GRID


# ======================================================================================
# grid
# ======================================================================================


@dataclass(frozen=True)
class Variant:
    """Extra runs: the grid with some axes replaced (``axes``) and parameters ``set``."""

    name: str
    axes: dict[str, list[Any]]
    set: dict[str, Any]
    scenarios: tuple[str, ...] | None = None


@dataclass
class Grid:
    """A study grid (see ``config/study.yaml``).

    Attributes:
        path: the grid file; name, description: for the report.
        scenarios: scenario name -> scenario params file (absolute).
        axes: parameter -> values; the base runs are every scenario x their product.
        set: parameters for every run.
        variants: extra run sets.
    """

    path: Path
    name: str
    description: str
    scenarios: dict[str, Path]
    axes: dict[str, list[Any]]
    set: dict[str, Any]
    variants: list[Variant] = field(default_factory=list)


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid.

    Attributes:
        id: unique, file-name safe (``linear_gravity=off_damping=off_k=2``, plus
            ``_<variant>`` for variant runs); the bag is ``<out>/bags/<id>``.
        scenario: scenario name; scenario_file: its params file.
        variant: ``base`` or the variant's name.
        values: the parameters this run sets, in order (``set`` first, then axes).
    """

    id: str
    scenario: str
    scenario_file: Path
    variant: str
    values: tuple[tuple[str, Any], ...]

    def overrides(self) -> list[str]:
        """``name:=value`` overrides, read back by :func:`redres_core.params.parse_override`."""
        return [f"{name}:={_yaml_value(value)}" for name, value in self.values]


class GridError(RedresError):
    """A grid file is malformed; the message names the file and the culprit."""


def _yaml_value(value: Any) -> str:
    """A parameter value as YAML text (strings quoted, so 'on' stays a string)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    raise TypeError(f"unsupported parameter value {value!r}")


def _id_value(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "-".join(_id_value(v) for v in value)
    return re.sub(r"[^A-Za-z0-9.+-]", "-", str(value))


def _check_values(file: Path, where: str, mapping: Any, *, lists: bool) -> dict[str, Any]:
    from redres_core.errors import ConfigError
    from redres_core.params import coerce

    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise GridError(f"{file}: '{where}' must be a mapping of parameter names")
    out: dict[str, Any] = {}
    for name, value in mapping.items():
        name = str(name)
        if lists:
            if not isinstance(value, list) or not value:
                raise GridError(f"{file}: {where}.{name} must be a non-empty list of values")
            values = value
        else:
            values = [value]
        for item in values:
            try:
                coerce(name, item)
            except ConfigError as err:
                raise GridError(f"{file}: {where}.{name}: {err}") from err
        out[name] = list(value) if lists else value
    return out


def load_grid(path: str | Path, *, extra_set: Mapping[str, Any] | None = None) -> Grid:
    """Read and check a grid file (scenario files exist, parameter names and values valid).

    Args:
        path: the grid YAML.
        extra_set: parameters added to the grid's ``set`` (``--set name:=value``).

    Raises:
        GridError: one line naming the file and what is wrong.
    """
    from redres_core.params import yaml_load

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise GridError(f"grid file '{file}' does not exist") from err
    except OSError as err:
        raise GridError(f"grid file '{file}' cannot be read: {err.strerror}") from err
    try:
        doc = yaml_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        raise GridError(f"grid file '{file}' is not valid YAML{line}") from err
    if not isinstance(doc, dict):
        raise GridError(f"{file}: a grid file is a mapping with 'scenarios' and 'axes'")
    unknown = sorted(set(map(str, doc)) - GRID_KEYS)
    if unknown:
        raise GridError(f"{file}: unknown key(s) {', '.join(unknown)} (known: "
                        f"{', '.join(sorted(GRID_KEYS))})")
    raw_sc = doc.get("scenarios")
    if not isinstance(raw_sc, dict) or not raw_sc:
        raise GridError(f"{file}: 'scenarios' must map scenario names to params files")
    scenarios: dict[str, Path] = {}
    for name, rel in raw_sc.items():
        if not isinstance(rel, str):
            raise GridError(f"{file}: scenarios.{name} must be a file path")
        if not re.fullmatch(r"[A-Za-z0-9_.+-]+", str(name)):
            raise GridError(f"{file}: scenario name '{name}' must be file-name safe "
                            "(letters, digits, _ . + -)")
        sc_path = Path(rel) if Path(rel).is_absolute() else (file.parent / rel)
        if not sc_path.is_file():
            raise GridError(f"{file}: scenarios.{name}: scenario file '{sc_path}' does not "
                            "exist")
        scenarios[str(name)] = sc_path.resolve()
    axes = _check_values(file, "axes", doc.get("axes"), lists=True)
    fixed = _check_values(file, "set", doc.get("set"), lists=False)
    if extra_set:
        fixed.update(_check_values(file, "--set", dict(extra_set), lists=False))
    variants: list[Variant] = []
    raw_var = doc.get("variants") or []
    if not isinstance(raw_var, list):
        raise GridError(f"{file}: 'variants' must be a list")
    names = {BASE_VARIANT}
    for i, var in enumerate(raw_var):
        if not isinstance(var, dict) or not isinstance(var.get("name"), str):
            raise GridError(f"{file}: variants[{i}] must be a mapping with a 'name'")
        vname = var["name"]
        bad = sorted(set(map(str, var)) - VARIANT_KEYS)
        if bad:
            raise GridError(f"{file}: variants[{i}] ({vname}): unknown key(s) "
                            f"{', '.join(bad)} (known: {', '.join(sorted(VARIANT_KEYS))})")
        if vname in names or not re.fullmatch(r"[A-Za-z0-9_+-]+", vname):
            raise GridError(f"{file}: variants[{i}]: name '{vname}' is reserved, repeated "
                            "or not file-name safe")
        names.add(vname)
        vsc = var.get("scenarios")
        if vsc is not None:
            if not isinstance(vsc, list) or any(s not in scenarios for s in vsc):
                raise GridError(f"{file}: variants[{i}] ({vname}): 'scenarios' must list "
                                f"names of 'scenarios' ({', '.join(scenarios)})")
            vsc = tuple(vsc)
        variants.append(Variant(
            vname, _check_values(file, f"variants[{i}].axes", var.get("axes"), lists=True),
            _check_values(file, f"variants[{i}].set", var.get("set"), lists=False), vsc))
    return Grid(path=file.resolve(), name=str(doc.get("name") or file.stem),
                description=str(doc.get("description") or "").strip(),
                scenarios=scenarios, axes=axes, set=fixed, variants=variants)


def _combos(axes: Mapping[str, list[Any]]) -> list[tuple[tuple[str, Any], ...]]:
    names = list(axes)
    return [tuple(zip(names, combo)) for combo in product(*(axes[n] for n in names))]


def expand(grid: Grid) -> list[RunSpec]:
    """Every run of the grid: base runs, then each variant's, in a stable order.

    A variant takes the grid's axes with its own ``axes`` replacing (or adding) some, and
    its ``set`` on top of the grid's. Run ids are unique.

    Raises:
        GridError: two runs get the same id.
    """
    specs: list[RunSpec] = []
    runs: list[tuple[str, dict[str, list[Any]], dict[str, Any], tuple[str, ...] | None]] = [
        (BASE_VARIANT, grid.axes, grid.set, None)]
    for var in grid.variants:
        axes = dict(grid.axes)
        axes.update(var.axes)
        fixed = dict(grid.set)
        fixed.update(var.set)
        for name in var.set:
            axes.pop(name, None)              # a variant's set value wins over an axis
        runs.append((var.name, axes, fixed, var.scenarios))
    seen: set[str] = set()
    for vname, axes, fixed, only in runs:
        for scenario, sc_file in grid.scenarios.items():
            if only is not None and scenario not in only:
                continue
            for combo in _combos(axes):
                values = tuple((n, v) for n, v in fixed.items() if n not in dict(combo))
                values += combo
                parts = [scenario] + [f"{n}={_id_value(v)}" for n, v in combo]
                if vname != BASE_VARIANT:
                    parts.append(vname)
                rid = "_".join(parts)
                if rid in seen:
                    raise GridError(f"{grid.path}: two runs are both named '{rid}'")
                seen.add(rid)
                specs.append(RunSpec(rid, scenario, sc_file, vname, values))
    return specs


def validate_specs(grid: Grid, specs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """Resolve every run's parameters (and build each distinct model once).

    Returns:
        The resolved flat parameter dicts, in ``specs`` order.

    Raises:
        GridError: naming the grid file, the run and the parameter at fault.
    """
    from redres_core.errors import RedresError
    from redres_core.params import load_scenario
    from redres_core.sim import build

    out = []
    built: set[str] = set()
    for spec in specs:
        try:
            params = load_scenario(spec.scenario_file, spec.overrides())
            key = repr(sorted((k, repr(v)) for k, v in params.items()
                              if k.startswith("robot.") or k in ("q0", "path")))
            if key not in built:
                build(params)
                built.add(key)
        except RedresError as err:
            raise GridError(f"{grid.path}: run {spec.id}: {err}") from err
        out.append(params)
    return out


def parse_set(texts: Sequence[str]) -> dict[str, Any]:
    """``name:=value`` texts into a dict (values read as YAML, checked by the schema)."""
    from redres_core.errors import ConfigError
    from redres_core.params import parse_override

    out: dict[str, Any] = {}
    for text in texts:
        try:
            name, value = parse_override(text)
        except ConfigError as err:
            raise RedresError(f"--set {text}: {err}") from err
        out[name] = value
    return out
