"""Planning scenarios: a system, an initial state, bounds, named regions, a spec and options.

A `Scenario` is built in code or loaded from TOML (`load_scenario`, `Scenario.from_toml`).
Built-in scenarios ship as package data in ``planners/scenarios/*.toml``: the paper's
``go-to-goal`` and ``multi-waypoint`` and the stlpy benchmark problems
(`builtin_scenarios`). A TOML file looks like::

    name = "go-to-goal"
    description = "..."
    system = "double-integrator-2d"        # or a table: [system] A = [[...]] B = [[...]]
    dt = 0.1                               # seconds (intervals in the spec are seconds)
    signals = ["x", "y", "vx", "vy"]       # channel names (default for the double integrator)
    x0 = [-0.6, -0.4, 0.0, 0.0]
    spec = "alw(not(X(1:2,t) in obstacle)) and ev_[15,20](X(1:2,t) in goal)"

    [constants]                            # optional: names usable in the spec (F[0,T])
    T = 20

    [bounds]
    state_lower = [-1, -1, -1, -1]
    state_upper = [1, 1, 1, 1]
    input_lower = [-0.25, -0.25]
    input_upper = [0.25, 0.25]

    [regions]
    obstacle = { lower = [-0.3, -0.5], upper = [0.2, 0.3] }      # a box
    goal = { xs = [0.3, 0.9, 0.9, 0.3], ys = [0.2, 0.2, 0.8, 0.8], role = "goal" }  # vertices

    [planner]                              # all optional
    objective = "min-input"                # or "max-rho"
    rho_min = 0.2
    big_m = "tight"                        # or a number, the paper's 1000.0
    horizon = 200                          # steps; default: the spec's horizon
    time_limit = 60.0                      # seconds
    mip_rel_gap = 1e-4
    input_weight = 0.0                     # lambda of max rho - lambda sum |u|

A ``[generate]`` table instead of explicit regions and spec builds stlpy's seeded
``RandomMultitarget`` layout (``kind = "random-multitarget"``, ``seed``, ``num_obstacles``,
``num_groups``, ``targets_per_group``, ``T`` in steps; the spec reads the constant ``T``).

Everything is validated with `ScenarioError` messages naming the file and the bad value:
unknown keys, missing fields, wrong shapes, ``x0`` outside the bounds, unknown regions in the
spec, malformed regions.
"""

from __future__ import annotations

import math
import numbers
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import numpy as np

from planners.errors import ScenarioError
from planners.models.dynamics import LinearSystem
from planners.models.dynamics import double_integrator_2d
from stljax.errors import FormulaError
from stljax.errors import ParseError
from stljax.errors import RegionError
from stljax.language.formula import Formula
from stljax.language.horizon import horizon as formula_horizon
from stljax.language.regions import Polytope

OBJECTIVES = ("min-input", "max-rho")
ROLES = ("obstacle", "goal", "region")

_SYSTEMS = {"double-integrator-2d": double_integrator_2d}
_DEFAULT_SIGNALS = {"double-integrator-2d": ("x", "y", "vx", "vy")}
_TOP_KEYS = {"name", "description", "system", "dt", "signals", "x0", "spec", "bounds",
             "regions", "planner", "generate", "constants"}
_BOUND_KEYS = {"state_lower", "state_upper", "input_lower", "input_upper"}
_PLANNER_KEYS = {"objective", "rho_min", "big_m", "horizon", "time_limit", "mip_rel_gap",
                 "input_weight", "threads"}
_REGION_KEYS = {"lower", "upper", "xs", "ys", "role"}
_SYSTEM_KEYS = {"A", "B", "C", "D"}
_GENERATE_KEYS = {"kind", "seed", "num_obstacles", "num_groups", "targets_per_group", "T",
                  "workspace", "obstacle_size", "target_size"}


@dataclass(frozen=True)
class PlannerOptions:
    """Planner options of a scenario (each can be overridden when planning).

    Attributes:
        objective: ``"min-input"`` (min sum |u| s.t. rho >= rho_min) or ``"max-rho"``.
        rho_min: required robustness (the margin of every predicate), >= 0.
        big_m: ``"tight"`` (per row, from the bounds) or a positive constant such as 1e3.
        horizon: planning horizon in steps (None: ``horizon(spec)``).
        time_limit: solver time limit in seconds.
        mip_rel_gap: relative MIP gap in [0, 1) (None: the planner's default for the
            objective).
        input_weight: lambda of ``max rho - lambda sum |u|`` (>= 0).
        threads: HiGHS threads (None: HiGHS's default).
    """

    objective: str = "min-input"
    rho_min: float = 0.0
    big_m: str | float = "tight"
    horizon: int | None = None
    time_limit: float = 60.0
    mip_rel_gap: float | None = None
    input_weight: float = 0.0
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ScenarioError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        _nonneg(self.rho_min, "rho_min")
        if self.big_m != "tight":
            if not _is_number(self.big_m) or self.big_m <= 0:
                raise ScenarioError(f"big_m must be 'tight' or a positive number, got "
                                    f"{self.big_m!r}")
        if self.horizon is not None and (not _is_int(self.horizon) or self.horizon < 1):
            raise ScenarioError(f"horizon must be a positive number of steps, got "
                                f"{self.horizon!r}")
        if not _is_number(self.time_limit) or not self.time_limit > 0:  # NaN too
            raise ScenarioError(f"time_limit must be a positive number of seconds, got "
                                f"{self.time_limit!r}")
        if self.mip_rel_gap is not None:
            _nonneg(self.mip_rel_gap, "mip_rel_gap")
            if self.mip_rel_gap >= 1:  # a relative gap of 1 or more proves nothing
                raise ScenarioError(f"mip_rel_gap must be below 1, got {self.mip_rel_gap!r}")
        _nonneg(self.input_weight, "input_weight")
        if self.threads is not None and (not _is_int(self.threads) or self.threads < 1):
            raise ScenarioError(f"threads must be a positive integer, got {self.threads!r}")


@dataclass(frozen=True, eq=False)
class Scenario:
    """A planning problem.

    Attributes:
        name: identifier (built-in name or file stem).
        system: the discrete `LinearSystem` (its ``dt`` is the sampling period).
        x0: ``(n,)`` initial state.
        state_lower, state_upper: ``(n,)`` state bounds (``±inf`` allowed).
        input_lower, input_upper: ``(m,)`` input bounds.
        regions: name -> `Polytope` (read-only mapping).
        spec: the specification text (seconds when parsed with ``dt``) or a `Formula` in steps.
        signals: names of the signal channels (outputs ``C x + D u``).
        options: `PlannerOptions`.
        roles: name -> ``"obstacle"``, ``"goal"`` or ``"region"`` (for plots).
        constants: names usable in the spec (numbers, e.g. interval bounds ``F[0,T]``, or
            coordinate lists).
        description: free text.
        source: where the scenario came from (file path or ``"built-in"``).
    """

    name: str
    system: LinearSystem
    x0: np.ndarray
    state_lower: np.ndarray
    state_upper: np.ndarray
    input_lower: np.ndarray
    input_upper: np.ndarray
    regions: Mapping[str, Polytope]
    spec: str | Formula
    signals: tuple[str, ...]
    options: PlannerOptions = field(default_factory=PlannerOptions)
    roles: Mapping[str, str] = field(default_factory=dict)
    constants: Mapping[str, float | tuple[float, ...]] = field(default_factory=dict)
    description: str = ""
    source: str = "code"

    def __post_init__(self) -> None:
        where = f"scenario {self.name!r}"
        if not isinstance(self.system, LinearSystem):
            raise ScenarioError(f"{where}: system must be a LinearSystem, got "
                                f"{type(self.system).__name__}")
        n, m, p = self.system.n_states, self.system.n_inputs, self.system.n_outputs
        for attr, size in (("x0", n), ("state_lower", n), ("state_upper", n),
                           ("input_lower", m), ("input_upper", m)):
            value = _vector(getattr(self, attr), size, f"{where}: {attr}",
                            allow_inf=attr != "x0")
            object.__setattr__(self, attr, value)
        for lo, hi, what in ((self.state_lower, self.state_upper, "state"),
                             (self.input_lower, self.input_upper, "input")):
            if np.any(lo > hi):
                k = int(np.argmax(lo > hi))
                raise ScenarioError(f"{where}: {what}_lower[{k}] = {lo[k]} > {what}_upper[{k}]"
                                    f" = {hi[k]}")
        outside = (self.x0 < self.state_lower) | (self.x0 > self.state_upper)
        if outside.any():
            k = int(np.argmax(outside))
            raise ScenarioError(
                f"{where}: x0[{k}] = {self.x0[k]} is outside the state bounds "
                f"[{self.state_lower[k]}, {self.state_upper[k]}]"
            )
        signals = tuple(self.signals)
        if len(signals) != p:
            raise ScenarioError(f"{where}: {len(signals)} signal names {list(signals)} for a "
                                f"system with {p} outputs")
        object.__setattr__(self, "signals", signals)
        regions = dict(self.regions)
        for key, region in regions.items():
            if not isinstance(region, Polytope):
                raise ScenarioError(f"{where}: region {key!r} must be a Polytope")
        object.__setattr__(self, "regions", MappingProxyType(regions))
        roles = {k: self.roles.get(k, "region") for k in regions}
        for key, role in roles.items():
            if role not in ROLES:
                raise ScenarioError(f"{where}: region {key!r} has unknown role {role!r} "
                                    f"(known: {', '.join(ROLES)})")
        object.__setattr__(self, "roles", MappingProxyType(roles))
        constants = dict(self.constants)
        for key, value in constants.items():
            if isinstance(value, list | tuple):
                if not all(_is_number(v) for v in value):
                    raise ScenarioError(f"{where}: constant {key!r} must be a number or a list "
                                        f"of numbers, got {value!r}")
                constants[key] = tuple(float(v) for v in value)
            elif not _is_number(value):
                raise ScenarioError(f"{where}: constant {key!r} must be a number or a list of "
                                    f"numbers, got {value!r}")
        object.__setattr__(self, "constants", MappingProxyType(constants))
        if not isinstance(self.options, PlannerOptions):
            raise ScenarioError(f"{where}: options must be PlannerOptions")
        if not isinstance(self.spec, str | Formula):
            raise ScenarioError(f"{where}: spec must be a string or a Formula")
        self.formula  # noqa: B018 - parse now so that errors surface at load time

    @property
    def dt(self) -> float:
        return self.system.dt

    @cached_property
    def formula(self) -> Formula:
        """The specification as a `Formula` (time in steps)."""
        if isinstance(self.spec, Formula):
            return self.spec
        from stljax.language.parser import parse

        try:
            return parse(self.spec, signals=self.signals, regions=dict(self.regions),
                         constants=dict(self.constants), dt=self.dt)
        except ParseError as exc:
            raise ScenarioError(f"scenario {self.name!r} ({self.source}): spec: {exc}") from None
        except (FormulaError, RegionError, ValueError, TypeError) as exc:
            raise ScenarioError(f"scenario {self.name!r} ({self.source}): spec: {exc}") from None

    @property
    def horizon(self) -> int:
        """Planning horizon in steps: the option, or the spec's horizon (at least 1)."""
        if self.options.horizon is not None:
            return int(self.options.horizon)
        return max(formula_horizon(self.formula), 1)

    def with_constants(self, **values: float) -> Scenario:
        """A copy with some spec constants changed (e.g. ``T`` of the stlpy scenarios)."""
        unknown = set(values) - set(self.constants)
        if unknown:
            raise ScenarioError(f"scenario {self.name!r} has no constant(s) {sorted(unknown)} "
                                f"(it has: {sorted(self.constants)})")
        return replace(self, constants={**self.constants, **values})

    def with_options(self, **changes) -> Scenario:
        """A copy with some `PlannerOptions` changed (``None`` values are ignored)."""
        changes = {k: v for k, v in changes.items() if v is not None}
        if not changes:
            return self
        unknown = set(changes) - _PLANNER_KEYS
        if unknown:
            raise ScenarioError(f"unknown planner options {sorted(unknown)}")
        return replace(self, options=replace(self.options, **changes))

    # -- TOML -----------------------------------------------------------------------------

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<string>", name: str | None = None
                  ) -> Scenario:
        """Parse and validate a scenario from TOML text (see the module docstring)."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
        return cls.from_dict(data, source=source, name=name)

    @classmethod
    def from_dict(cls, data: Mapping, *, source: str = "<dict>", name: str | None = None
                  ) -> Scenario:
        """Validate a scenario from a parsed TOML table."""
        where = source
        _keys(data, _TOP_KEYS, where)
        scenario_name = str(data.get("name", name or Path(source).stem))
        system, default_signals = _system(data, where)
        signals = data.get("signals", default_signals)
        if signals is None:
            raise ScenarioError(f"{where}: 'signals' is required for a system given by "
                                "matrices (one name per output)")
        if not isinstance(signals, list | tuple) or not all(isinstance(s, str) for s in signals):
            raise ScenarioError(f"{where}: signals must be a list of names, got {signals!r}")
        x0 = _required(data, "x0", where)
        bounds = data.get("bounds", {})
        _table(bounds, "bounds", where)
        _keys(bounds, _BOUND_KEYS, f"{where} [bounds]")
        n, m = system.n_states, system.n_inputs
        state_lower = bounds.get("state_lower", [-math.inf] * n)
        state_upper = bounds.get("state_upper", [math.inf] * n)
        input_lower = bounds.get("input_lower", [-math.inf] * m)
        input_upper = bounds.get("input_upper", [math.inf] * m)
        planner = data.get("planner", {})
        _table(planner, "planner", where)
        _keys(planner, _PLANNER_KEYS, f"{where} [planner]")
        try:
            options = PlannerOptions(**planner)
        except ScenarioError as exc:
            raise ScenarioError(f"{where} [planner]: {exc}") from None
        except TypeError as exc:  # pragma: no cover - keys are checked above
            raise ScenarioError(f"{where} [planner]: {exc}") from None
        if "generate" in data:
            if "regions" in data or "spec" in data:
                raise ScenarioError(f"{where}: give either [generate] or regions and spec")
            regions, roles, spec, generated = _generate(data["generate"], where)
            if "constants" in data:
                raise ScenarioError(f"{where}: [generate] sets the constant T itself")
            data = {**data, "constants": {"T": generated * float(system.dt)}}
        else:
            regions, roles = _regions(data.get("regions", {}), where)
            spec = _required(data, "spec", where)
            if not isinstance(spec, str):
                raise ScenarioError(f"{where}: spec must be a string, got {spec!r}")
        constants = data.get("constants", {})
        _table(constants, "constants", where)
        description = data.get("description", "")
        if not isinstance(description, str):
            raise ScenarioError(f"{where}: description must be a string")
        try:
            return cls(
                name=scenario_name, system=system, x0=x0, state_lower=state_lower,
                state_upper=state_upper, input_lower=input_lower, input_upper=input_upper,
                regions=regions, spec=spec, signals=tuple(signals), options=options,
                roles=roles, constants=constants, description=description, source=source,
            )
        except ScenarioError as exc:
            message = str(exc)
            if source not in message:
                message = f"{source}: {message}"
            raise ScenarioError(message) from None


# ---------------------------------------------------------------------------------------------
# Loading


def builtin_scenarios() -> tuple[str, ...]:
    """Names of the built-in scenarios, sorted."""
    folder = resources.files("planners") / "scenarios"
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (see `builtin_scenarios`) or a TOML file by path.

    Raises:
        ScenarioError: unknown name, unreadable file, or an invalid scenario.
    """
    text_name = str(name_or_path)
    if text_name in builtin_scenarios():
        resource = resources.files("planners") / "scenarios" / f"{text_name}.toml"
        return Scenario.from_toml(resource.read_text(encoding="utf-8"),
                                  source=f"built-in:{text_name}", name=text_name)
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        known = ", ".join(builtin_scenarios())
        raise ScenarioError(f"unknown scenario {text_name!r}: not a built-in ({known}) and no "
                            "such file")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {text_name!r}: {exc.strerror}") from None
    return Scenario.from_toml(text, source=str(path), name=path.stem)


# ---------------------------------------------------------------------------------------------
# Validation helpers


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _nonneg(value: object, what: str) -> None:
    if not _is_number(value) or not math.isfinite(value) or value < 0:
        raise ScenarioError(f"{what} must be a finite number >= 0, got {value!r}")


def _keys(table: Mapping, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))} "
                            f"(allowed: {', '.join(sorted(allowed))})")


def _table(value: object, key: str, where: str) -> None:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: [{key}] must be a table")


def _required(data: Mapping, key: str, where: str):
    if key not in data:
        raise ScenarioError(f"{where}: missing required field {key!r}")
    return data[key]


def _vector(value: object, size: int, what: str, *, allow_inf: bool) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{what} must be a list of {size} numbers, got {value!r}") from None
    if array.shape != (size,):
        raise ScenarioError(f"{what} must have {size} entries, got shape {array.shape}: "
                            f"{np.asarray(value).tolist()}")
    if np.isnan(array).any() or (not allow_inf and not np.isfinite(array).all()):
        raise ScenarioError(f"{what} has NaN or infinite entries: {array.tolist()}")
    array.setflags(write=False)
    return array


def _system(data: Mapping, where: str) -> tuple[LinearSystem, tuple[str, ...] | None]:
    spec = _required(data, "system", where)
    dt = _required(data, "dt", where)
    if not _is_number(dt) or dt <= 0:
        raise ScenarioError(f"{where}: dt must be a positive number of seconds, got {dt!r}")
    if isinstance(spec, str):
        if spec not in _SYSTEMS:
            raise ScenarioError(f"{where}: unknown system {spec!r} (known: "
                                f"{', '.join(sorted(_SYSTEMS))}, or a table with A and B)")
        return _SYSTEMS[spec](float(dt)), _DEFAULT_SIGNALS.get(spec)
    if not isinstance(spec, Mapping):
        raise ScenarioError(f"{where}: system must be a name or a table with A and B")
    _keys(spec, _SYSTEM_KEYS, f"{where} [system]")
    A = _required(spec, "A", f"{where} [system]")
    B = _required(spec, "B", f"{where} [system]")
    try:
        A_arr = np.array(A, dtype=float)
        n = A_arr.shape[0]
        C = spec.get("C", np.eye(n).tolist())
        D = spec.get("D", np.zeros((np.shape(C)[0], np.shape(B)[1])).tolist())
        return LinearSystem(A, B, C, D, float(dt)), None
    except (ValueError, TypeError, IndexError) as exc:
        raise ScenarioError(f"{where} [system]: {exc}") from None


def _regions(table: object, where: str):
    _table(table, "regions", where)
    regions: dict[str, Polytope] = {}
    roles: dict[str, str] = {}
    for key, value in table.items():
        at = f"{where} [regions] {key}"
        if not isinstance(value, Mapping):
            raise ScenarioError(f"{at}: must be a table such as {{ lower = [...], upper = [...] }}"
                                " or { xs = [...], ys = [...] }")
        _keys(value, _REGION_KEYS, at)
        has_box = "lower" in value or "upper" in value
        has_vertices = "xs" in value or "ys" in value
        try:
            if has_box and not has_vertices:
                lower, upper = _required(value, "lower", at), _required(value, "upper", at)
                regions[key] = Polytope.from_box(lower, upper, name=key)
            elif has_vertices and not has_box:
                xs, ys = _required(value, "xs", at), _required(value, "ys", at)
                regions[key] = Polytope.from_coordinate_lists(xs, ys, name=key)
            else:
                raise ScenarioError(f"{at}: give either lower/upper (a box) or xs/ys (vertices)")
        except (RegionError, ValueError, TypeError) as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(f"{at}: {exc}") from None
        role = value.get("role", "region")
        if role not in ROLES:
            raise ScenarioError(f"{at}: unknown role {role!r} (known: {', '.join(ROLES)})")
        roles[key] = role
    return regions, roles


def _generate(table: object, where: str):
    """stlpy's ``RandomMultitarget``: seeded obstacles and target groups (legacy NumPy RNG)."""
    _table(table, "generate", where)
    at = f"{where} [generate]"
    _keys(table, _GENERATE_KEYS, at)
    kind = _required(table, "kind", at)
    if kind != "random-multitarget":
        raise ScenarioError(f"{at}: unknown kind {kind!r} (known: random-multitarget)")
    params = {}
    for key, default in (("seed", 0), ("num_obstacles", 1), ("num_groups", 3),
                         ("targets_per_group", 2), ("T", 25)):
        value = table.get(key, default)
        if not _is_int(value) or value < (0 if key in ("seed", "num_obstacles") else 1):
            raise ScenarioError(f"{at}: {key} must be a non-negative integer, got {value!r}")
        params[key] = int(value)
    workspace = float(table.get("workspace", 9.0))
    obstacle_size = float(table.get("obstacle_size", 2.0))
    target_size = float(table.get("target_size", 1.0))
    rng = np.random.RandomState(params["seed"])  # the same draws as stlpy's np.random.seed
    regions: dict[str, Polytope] = {}
    roles: dict[str, str] = {}
    obstacles = []
    for i in range(params["num_obstacles"]):
        x, y = rng.uniform(0, workspace), rng.uniform(0, workspace)
        key = f"obstacle{i + 1}"
        regions[key] = Polytope.from_box([x, y], [x + obstacle_size, y + obstacle_size],
                                         name=key)
        roles[key] = "obstacle"
        obstacles.append(key)
    groups = []
    for g in range(params["num_groups"]):
        members = []
        for j in range(params["targets_per_group"]):
            x, y = rng.uniform(0, workspace), rng.uniform(0, workspace)
            key = f"target{g + 1}_{j + 1}"
            regions[key] = Polytope.from_box([x, y], [x + target_size, y + target_size],
                                             name=key)
            roles[key] = "goal"
            members.append(key)
        groups.append(members)
    parts = []
    if obstacles:
        avoid = " & ".join(f"!((x, y) in {o})" for o in obstacles)
        parts.append(f"G[0,T]({avoid})")
    for members in groups:
        parts.append("(" + " | ".join(f"F[0,T]((x, y) in {t})" for t in members) + ")")
    return regions, roles, " & ".join(parts), params["T"]
