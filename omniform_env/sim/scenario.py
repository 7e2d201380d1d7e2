"""Scenarios: formation tasks as validated data loaded from ``configs/*.yaml``.

A scenario says who follows whom, the desired image position of each followed
robot, the leaders' schedules, initial states, actuator limits, reward and
termination. The simulator knows nothing of any particular formation; adding a
formation means adding a YAML file here.

Every key is checked on load: an unknown key, a missing required key or a bad
value raises :class:`ScenarioError` naming it (``followers[1].alpha_d``).
"""

from __future__ import annotations

import copy
import math
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from .sensor_config import SensorConfig

__all__ = [
    "ScenarioError",
    "Scenario",
    "Leader",
    "Follower",
    "DEFAULTS",
    "CONFIG_DIR",
    "scenario_files",
    "load_scenario",
    "merge_overrides",
    "read_yaml",
    "MAX_MAGNITUDE",
    "MAX_STEPS",
    "MAX_SUBSTEPS",
]

def _config_dir() -> Path:
    """``configs/`` of the repository (editable install) or as installed beside the package."""
    package = Path(__file__).resolve().parent.parent
    for candidate in (package / "configs", package.parent / "configs"):
        if (candidate / "scenarios").is_dir():
            return candidate
    return package / "configs"


CONFIG_DIR = _config_dir()


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message names the key."""


MAX_MAGNITUDE = 1e9
"""Largest magnitude of any number in a scenario: beyond it products of poses, speeds and times overflow."""
MAX_STEPS = 1_000_000
"""Most steps (``duration / dt``) an episode may have: the harness records every step of an episode."""
MAX_SUBSTEPS = 1000
"""Most integration substeps per step (each is a Python-level pass over every world)."""
MIN_ERROR_SCALE = 1e-12
"""Smallest ``reward.error_scale``: below it ``|e| / error_scale`` overflows for image errors of order 1."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a mapping with a repeated key (plain YAML keeps the last one)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, (str, int, float)):  # other keys are left to the parser to refuse
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (each key may appear once)", key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


def read_yaml(path: str | Path, error: type[Exception] = None):
    """Parse the YAML file ``path`` strictly: UTF-8 text, no repeated keys.

    A missing file, non-UTF-8 bytes or invalid YAML raise ``error`` (default
    :class:`ScenarioError`) naming the file.
    """
    error = error or ScenarioError
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise error(f"file not found: {path}") from None
    except IsADirectoryError:
        raise error(f"{path} is a folder, not a YAML file") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}: {exc.object[exc.start:exc.start + 1]!r})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    except RecursionError:  # yaml's composer recurses once per level of nesting
        raise error(f"{path}: nested too deeply to parse (hundreds of levels; a config needs a few)") from None


# ----------------------------------------------------------------------------- value checks


def _number(value, where: str, *, low=None, high=None, low_open=False, high_open=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(f"{where} must be finite, got {value!r}")
    if abs(x) > MAX_MAGNITUDE:
        raise ScenarioError(f"{where} must be at most {MAX_MAGNITUDE:g} in magnitude, got {value!r}")
    if low is not None and (x < low or (low_open and x == low)):
        raise ScenarioError(f"{where} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and (x > high or (high_open and x == high)):
        raise ScenarioError(f"{where} must be {'<' if high_open else '<='} {high}, got {value!r}")
    return x


def _integer(value, where: str, *, low=None, high=None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{where} must be an integer, got {value!r}")
    if low is not None and value < low:
        raise ScenarioError(f"{where} must be >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ScenarioError(f"{where} must be <= {high}, got {value!r}")
    return int(value)


def _boolean(value, where: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{where} must be true or false, got {value!r}")
    return value


def _string(value, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ScenarioError(f"{where} must be a non-empty string, got {value!r}")
    return value


def _vector(value, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ScenarioError(f"{where} must be a list of {n} numbers, got {value!r}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def _interval(value, where: str, *, low=None) -> tuple[float, float]:
    lo, hi = _vector(value, 2, where)
    if lo > hi:
        raise ScenarioError(f"{where} must be [low, high] with low <= high, got {value!r}")
    if low is not None and lo < low:
        raise ScenarioError(f"{where} must lie in [{low}, inf), got {value!r}")
    return lo, hi


def _mapping(value, where: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{where or 'scenario'} must be a mapping, got {value!r}")
    unknown = sorted(str(k) for k in set(value) - set(allowed))  # str: YAML keys may be numbers
    if unknown:
        prefix = f"{where}." if where else ""
        raise ScenarioError(
            f"unknown key {prefix}{unknown[0]!s} (allowed: {', '.join(sorted(allowed))})")
    missing = sorted(set(required) - set(value))
    if missing:
        prefix = f"{where}." if where else ""
        raise ScenarioError(f"missing required key {prefix}{missing[0]}")
    return value


# ----------------------------------------------------------------------------- data


@dataclass(frozen=True, kw_only=True)
class Leader:
    """A leader robot: initial pose and a schedule of piecewise constant (v, omega)."""

    name: str
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    schedule: tuple[tuple[float, float, float], ...] | None  # (t_start, v, omega); None: random


@dataclass(frozen=True)
class Follower:
    """A follower: whom it follows, its desired image position and its initial pose rule."""

    name: str
    follows: str
    r_d: float
    alpha_d: float
    init_slot_of: str | None  # start in this follower's desired slot (its own if None)
    init_offset: tuple[float, float, float] | None  # pose in the followed robot's frame


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A validated formation task (see ``configs/*.yaml`` for the documented keys).

    The field defaults are the defaults of the optional YAML keys: the parser
    reads them from here (:data:`DEFAULTS`), so each is declared once.
    """

    name: str
    task_id: str
    description: str = ""
    dt: float
    substeps: int = 1
    duration: float
    z_ground: float = -1.0
    r_min: float = 0.1
    r_max: float = 0.9
    robot_radius: float = 0.15
    leaders: tuple[Leader, ...]
    followers: tuple[Follower, ...]
    random_schedule: dict = field(default_factory=dict)
    init_noise_xy: float = 0.0
    init_noise_theta: float = 0.0
    k1: float = 2.5
    k2: float = 1.76
    v_max: float = 1.0
    omega_max: float = 1.0
    actuator_limits: bool = True
    effort_weight: float = 0.01
    termination_penalty: float = 0.0
    error_shape: str = "linear"
    error_scale: float = 1e-3
    precision_bonus: float = 0.0
    terminate_lost: bool = True
    terminate_collision: bool = True
    obs_mode: str = "oracle"
    sensor: dict = field(default_factory=dict)
    source: str = ""
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def num_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def robot_names(self) -> tuple[str, ...]:
        return tuple(l_.name for l_ in self.leaders) + tuple(f.name for f in self.followers)


DEFAULTS: dict[str, Any] = {f.name: f.default for f in fields(Scenario) if f.default is not MISSING}
"""Default of each optional scenario key, by :class:`Scenario` field (``camera.z_ground`` -> ``z_ground``)."""
_LEADER_POSE = next(f.default for f in fields(Leader) if f.name == "pose")

_TOP_KEYS = {
    "name", "id", "description", "dt", "substeps", "duration", "camera", "robot_radius",
    "leaders", "random_schedule", "followers", "init_noise", "controller", "actuators",
    "reward", "termination", "obs_mode", "sensor",
}
_REQUIRED = {"name", "id", "dt", "duration", "leaders", "followers"}
ERROR_SHAPES = ("linear", "log")  # reward.error_shape: -|e|, or -log(1 + |e| / error_scale)


def _parse_leader(i: int, spec) -> Leader:
    where = f"leaders[{i}]"
    spec = _mapping(spec, where, {"pose", "schedule"}, {"schedule"})
    pose = _vector(spec.get("pose", _LEADER_POSE), 3, f"{where}.pose")
    sched = spec["schedule"]
    if sched == "random":
        return Leader(name=f"leader_{i}", pose=pose, schedule=None)
    if not isinstance(sched, list) or not sched:
        raise ScenarioError(f"{where}.schedule must be 'random' or a non-empty list of {{t, v, omega}}")
    segs = []
    for j, seg in enumerate(sched):
        w = f"{where}.schedule[{j}]"
        seg = _mapping(seg, w, {"t", "v", "omega"}, {"t", "v", "omega"})
        segs.append((_number(seg["t"], f"{w}.t", low=0.0), _number(seg["v"], f"{w}.v"),
                     _number(seg["omega"], f"{w}.omega")))
    if segs[0][0] != 0.0:
        raise ScenarioError(f"{where}.schedule[0].t must be 0, got {segs[0][0]!r}")
    for j in range(1, len(segs)):
        if segs[j][0] <= segs[j - 1][0]:
            raise ScenarioError(f"{where}.schedule[{j}].t must increase, got {segs[j][0]!r}")
    return Leader(name=f"leader_{i}", pose=pose, schedule=tuple(segs))


def _parse_follower(i: int, spec, r_min: float, r_max: float) -> Follower:
    where = f"followers[{i}]"
    spec = _mapping(spec, where, {"follows", "r_d", "alpha_d", "alpha_d_deg", "init"},
                    {"follows", "r_d"})
    if ("alpha_d" in spec) == ("alpha_d_deg" in spec):
        raise ScenarioError(f"{where} needs exactly one of alpha_d (radians) or alpha_d_deg")
    alpha = (_number(spec["alpha_d"], f"{where}.alpha_d") if "alpha_d" in spec
             else math.radians(_number(spec["alpha_d_deg"], f"{where}.alpha_d_deg")))
    # inside the sensor's annulus r_min < r_d < r_max: elsewhere the follower would end lost on step 1
    r_d = _number(spec["r_d"], f"{where}.r_d", low=r_min, high=r_max, low_open=True, high_open=True)
    if abs(r_d * math.cos(alpha)) < 1e-3:
        raise ScenarioError(f"{where}: desired pixel has x = r_d cos(alpha_d) ~ 0, where H is singular")
    init = _mapping(spec.get("init", {}), f"{where}.init", {"slot_of", "offset"})
    if "slot_of" in init and "offset" in init:
        raise ScenarioError(f"{where}.init takes slot_of or offset, not both")
    slot_of = _string(init["slot_of"], f"{where}.init.slot_of") if "slot_of" in init else None
    offset = _vector(init["offset"], 3, f"{where}.init.offset") if "offset" in init else None
    return Follower(f"follower_{i}", _string(spec["follows"], f"{where}.follows"), r_d, alpha,
                    slot_of, offset)


def _check_graph(leaders, followers) -> None:
    names = {l_.name for l_ in leaders} | {f.name for f in followers}
    parent = {}
    for i, f in enumerate(followers):
        if f.follows not in names:
            raise ScenarioError(f"followers[{i}].follows names unknown robot {f.follows!r} "
                                f"(robots: {', '.join(sorted(names))})")
        if f.follows == f.name:
            raise ScenarioError(f"followers[{i}].follows names itself")
        parent[f.name] = f.follows
        if f.init_slot_of is not None and f.init_slot_of not in {g.name for g in followers}:
            raise ScenarioError(f"followers[{i}].init.slot_of names unknown follower {f.init_slot_of!r}")
        if f.init_slot_of == f.name:
            raise ScenarioError(f"followers[{i}].init.slot_of names itself (leave slot_of out to start in its "
                                f"own slot)")
    for start in parent:  # the formation graph must be a forest rooted at leaders
        seen, node = set(), start
        while node in parent:
            if node in seen:
                raise ScenarioError(f"formation graph has a cycle through {start!r}")
            seen.add(node)
            node = parent[node]


def _check_placement(followers, z_ground: float, robot_radius: float, collisions: bool) -> None:
    """Followers that would stand on one another: one desired slot for two, one start for two, robots too wide.

    Two followers of one robot with the same desired pixel (r_d, alpha_d) share a slot:
    refused always (a formation has one robot per slot). With collisions terminating
    (``collisions``) also: two that start in the same slot (``init.slot_of``) or at the
    same offset (on top of each other, up to the initial noise), and a ``robot_radius``
    of half the ground distance of a desired slot (NOTES: rho = |Z_ground| 2 r_d / (1 - r_d^2))
    or more, which touches the robot it follows. Each would collide on its first step.
    """
    def slot_of(follows, f):  # the desired pixel beside ``follows``, angles compared modulo 2 pi
        return (follows, round(f.r_d, 12), round(math.remainder(f.alpha_d, 2 * math.pi), 12))

    names = {f.name: f for f in followers}
    slots, starts = {}, {}
    for i, f in enumerate(followers):
        slot = slot_of(f.follows, f)
        if slot in slots:
            raise ScenarioError(f"followers[{slots[slot]}] and followers[{i}] follow {f.follows!r} at the same "
                                f"desired pixel (r_d {f.r_d:g}, alpha_d {f.alpha_d:g}): they would share one slot")
        slots[slot] = i
        if not collisions:
            continue
        if f.init_offset is not None:
            start = (f.follows, "offset", tuple(round(x, 12) for x in f.init_offset))
        else:
            start = slot_of(f.follows, names[f.init_slot_of] if f.init_slot_of is not None else f)
        if start in starts:
            raise ScenarioError(f"followers[{starts[start]}] and followers[{i}] start at the same place beside "
                                f"{f.follows!r} (init.slot_of / init.offset): they would collide on the first step")
        starts[start] = i
    if not collisions:
        return
    nearest = min(range(len(followers)), key=lambda k: followers[k].r_d)
    r_d = followers[nearest].r_d
    bound = 0.5 * abs(z_ground) * 2.0 * r_d / (1.0 - r_d * r_d)
    if robot_radius >= bound:
        raise ScenarioError(f"robot_radius must be < {bound:.4g} (half the ground distance of followers[{nearest}]'s "
                            f"desired slot, r_d {r_d:g}: a wider robot touches the one it follows), got "
                            f"{robot_radius:g}")


def _block(data: dict, key: str, allowed: set[str]) -> dict:
    """The optional mapping ``data[key]`` ({} when absent), its keys checked."""
    return _mapping(data.get(key, {}), key, allowed)


def _parse_timing(data: dict) -> dict[str, Any]:
    dt = _number(data["dt"], "dt", low=0.0, low_open=True)
    duration = _number(data["duration"], "duration", low=dt)
    if abs(duration / dt - round(duration / dt)) > 1e-6:
        raise ScenarioError(f"duration must be a whole number of steps dt, got {duration} / {dt}")
    if round(duration / dt) > MAX_STEPS:
        raise ScenarioError(f"duration must be at most {MAX_STEPS} steps of dt, got {duration} / {dt} "
                            f"= {round(duration / dt)} steps")
    return {"dt": dt, "duration": duration,
            "substeps": _integer(data.get("substeps", DEFAULTS["substeps"]), "substeps", low=1, high=MAX_SUBSTEPS)}


def _parse_camera(data: dict) -> dict[str, float]:
    cam = _block(data, "camera", {"z_ground", "r_min", "r_max"})
    r_max = _number(cam.get("r_max", DEFAULTS["r_max"]), "camera.r_max", low=0.0, high=1.0, low_open=True,
                    high_open=True)
    return {"z_ground": _number(cam.get("z_ground", DEFAULTS["z_ground"]), "camera.z_ground", high=0.0,
                                high_open=True),
            "r_min": _number(cam.get("r_min", DEFAULTS["r_min"]), "camera.r_min", low=0.0, high=r_max,
                             high_open=True),
            "r_max": r_max}


def _parse_robots(data: dict, r_min: float, r_max: float) -> dict[str, tuple]:
    """Leaders and followers, the formation graph checked (followers' r_d in the annulus ``(r_min, r_max)``)."""
    for key in ("leaders", "followers"):
        if not isinstance(data[key], list) or not data[key]:
            raise ScenarioError(f"{key} must be a non-empty list")
    leaders = tuple(_parse_leader(i, s) for i, s in enumerate(data["leaders"]))
    followers = tuple(_parse_follower(i, s, r_min, r_max) for i, s in enumerate(data["followers"]))
    _check_graph(leaders, followers)
    return {"leaders": leaders, "followers": followers}


def _parse_random_schedule(data: dict, leaders: tuple[Leader, ...]) -> dict:
    """The ranges random leader schedules are drawn from ({} when no leader is random and none given)."""
    if not any(l_.schedule is None for l_ in leaders) and "random_schedule" not in data:
        return {}
    keys = {"segment_duration", "v", "omega"}
    spec = _mapping(data.get("random_schedule", {}), "random_schedule", keys, keys)
    rs = {k: _interval(spec[k], f"random_schedule.{k}") for k in ("segment_duration", "v", "omega")}
    if rs["segment_duration"][0] <= 0:
        raise ScenarioError("random_schedule.segment_duration must be positive")
    return rs


def _parse_init_noise(data: dict) -> dict[str, float]:
    noise = _block(data, "init_noise", {"xy", "theta"})
    return {"init_noise_xy": _number(noise.get("xy", DEFAULTS["init_noise_xy"]), "init_noise.xy", low=0.0),
            "init_noise_theta": _number(noise.get("theta", DEFAULTS["init_noise_theta"]), "init_noise.theta",
                                        low=0.0)}


def _parse_control(data: dict) -> dict[str, Any]:
    """The ``controller`` gains of eq. (13) and the ``actuators`` scale and limits."""
    ctrl = _block(data, "controller", {"k1", "k2"})
    act = _block(data, "actuators", {"v_max", "omega_max", "limits"})
    positive = {"low": 0.0, "low_open": True}
    return {"k1": _number(ctrl.get("k1", DEFAULTS["k1"]), "controller.k1", **positive),
            "k2": _number(ctrl.get("k2", DEFAULTS["k2"]), "controller.k2", **positive),
            "v_max": _number(act.get("v_max", DEFAULTS["v_max"]), "actuators.v_max", **positive),
            "omega_max": _number(act.get("omega_max", DEFAULTS["omega_max"]), "actuators.omega_max", **positive),
            "actuator_limits": _boolean(act.get("limits", DEFAULTS["actuator_limits"]), "actuators.limits")}


def _parse_reward(data: dict) -> dict[str, Any]:
    rew = _block(data, "reward",
                 {"effort_weight", "termination_penalty", "error_shape", "error_scale", "precision_bonus"})
    error_shape = _string(rew.get("error_shape", DEFAULTS["error_shape"]), "reward.error_shape")
    if error_shape not in ERROR_SHAPES:
        raise ScenarioError(f"reward.error_shape must be one of {', '.join(ERROR_SHAPES)}, got {error_shape!r}")
    out = {key: _number(rew.get(key, DEFAULTS[key]), f"reward.{key}", low=0.0)
           for key in ("effort_weight", "termination_penalty", "precision_bonus")}
    out["error_scale"] = _number(rew.get("error_scale", DEFAULTS["error_scale"]), "reward.error_scale",
                                 low=MIN_ERROR_SCALE)
    return dict(out, error_shape=error_shape)


def _parse_termination(data: dict) -> dict[str, bool]:
    term = _block(data, "termination", {"lost", "collision"})
    return {"terminate_lost": _boolean(term.get("lost", DEFAULTS["terminate_lost"]), "termination.lost"),
            "terminate_collision": _boolean(term.get("collision", DEFAULTS["terminate_collision"]),
                                            "termination.collision")}


def parse_scenario(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) and return a :class:`Scenario`.

    Block by block (camera, robots, random schedule, initial noise, control,
    reward, termination, sensor, timing); each error names its key.
    """
    data = _mapping(data, "", _TOP_KEYS, _REQUIRED)
    camera = _parse_camera(data)
    robots = _parse_robots(data, camera["r_min"], camera["r_max"])
    blocks = {**camera, **robots, "random_schedule": _parse_random_schedule(data, robots["leaders"]),
              **_parse_init_noise(data), **_parse_control(data), **_parse_reward(data), **_parse_termination(data)}
    sensor = data.get("sensor", {})
    if not isinstance(sensor, dict):
        raise ScenarioError(f"sensor must be a mapping, got {sensor!r}")
    try:
        SensorConfig.from_dict(sensor)                # validated here, at load; kept as written (numbers or names)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    robot_radius = _number(data.get("robot_radius", DEFAULTS["robot_radius"]), "robot_radius", low=0.0, low_open=True)
    _check_placement(robots["followers"], camera["z_ground"], robot_radius, blocks["terminate_collision"])
    return Scenario(
        name=_string(data["name"], "name"),
        task_id=_string(data["id"], "id"),
        description=str(data.get("description", DEFAULTS["description"])),
        **_parse_timing(data),
        robot_radius=robot_radius,
        **blocks,
        obs_mode=_string(data.get("obs_mode", DEFAULTS["obs_mode"]), "obs_mode"),
        sensor=copy.deepcopy(sensor),
        source=source,
        raw=copy.deepcopy(data),
    )


def scenario_files() -> dict[str, Path]:
    """The shipped scenario files by name (``configs/scenarios/<name>.yaml``)."""
    return {p.stem: p for p in sorted((CONFIG_DIR / "scenarios").glob("*.yaml"))}


def merge_overrides(data: dict, overrides: dict) -> dict:
    """Return ``data`` with ``overrides`` applied: mappings merge key by key, other values replace."""
    out = copy.deepcopy(data)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_overrides(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_scenario(scenario: str | Path | dict | Scenario, **overrides: Any) -> Scenario:
    """Load a scenario by shipped name (``"v_formation"``), YAML path, mapping or Scenario.

    ``overrides`` are scenario keys merged into the file (``dt=0.1``,
    ``actuators={"limits": True}``); unknown keys are errors like any other.
    """
    if isinstance(scenario, Scenario):
        if not overrides:
            return scenario
        return parse_scenario(merge_overrides(scenario.raw, overrides), scenario.source)
    if isinstance(scenario, dict):
        return parse_scenario(merge_overrides(scenario, overrides))
    text = str(scenario)
    files = scenario_files()
    if text in files:
        path = files[text]
    elif text.endswith((".yaml", ".yml")) or Path(text).is_file():
        path = Path(text)
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {text}")
    else:
        raise ScenarioError(f"unknown scenario {text!r} (shipped: {', '.join(files)}; or a .yaml path)")
    data = read_yaml(path)
    if data is not None and not isinstance(data, dict):
        raise ScenarioError(f"{path.name}: a scenario file must be a mapping of keys, got {type(data).__name__}")
    # a shipped file by its place in the package, the same on every machine; any other by its path
    source = f"configs/scenarios/{path.name}" if text in files else str(path)
    try:
        return parse_scenario(merge_overrides(data or {}, overrides), source)
    except ScenarioError as exc:
        raise ScenarioError(f"{path.name}: {exc}") from None
