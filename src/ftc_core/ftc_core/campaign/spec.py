"""A campaign spec: a base params file, a seed and variations of parameter draws.

Every drawn value comes from its own generator seeded by (seed, variation, index, parameter)
alone, so a scenario is the same whichever worker draws it, in whatever order, and adding a
parameter to a variation does not change the draws of the others.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import zlib
from typing import Any

import numpy as np
import yaml

from ..params import REMOVED, SPEC_BY_NAME, ParameterError, Params, joint_count, load

DRAW_KINDS = ("uniform", "normal", "choice", "randint", "target_on_manifold")


class SpecError(ValueError):
    """A spec that cannot run; ``problems`` names every bad entry found."""

    def __init__(self, path: str, problems: list[str]) -> None:
        shown = problems[:20] + ([f"... and {len(problems) - 20} more"]
                                 if len(problems) > 20 else [])
        super().__init__(f"{path}: {len(problems)} problem(s):\n  " + "\n  ".join(shown))
        self.problems = problems


@dataclasses.dataclass(frozen=True)
class Variation:
    name: str
    count: int
    params: dict[str, Any]       # parameter -> fixed value or draw (as written in the spec)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One run of a campaign: what a worker needs, and nothing else."""

    variation: str
    index: int
    base: str                    # the base params file (absolute path)
    overrides: dict[str, Any]    # the drawn values (JSON-able)

    @property
    def key(self) -> tuple[str, int]:
        return (self.variation, self.index)


@dataclasses.dataclass(frozen=True)
class CampaignSpec:
    path: str
    base: str
    seed: int
    common: dict[str, Any]       # applied to every variation before its own params
    variations: tuple[Variation, ...]

    def scenarios(self) -> list[Scenario]:
        """Every scenario, drawn and checked: a draw the parameter table refuses (e.g. a
        negative mass from a normal draw) is a SpecError naming it, before anything runs."""
        try:
            base = load(self.base)
        except ParameterError as exc:
            raise SpecError(self.path, [f"base: {exc}"]) from None
        out: list[Scenario] = []
        probs: list[str] = []
        for v in self.variations:
            entries = {**self.common, **v.params}
            bad = 0
            for i in range(v.count):
                try:
                    ov = draw_overrides(base, entries, self.seed, v.name, i)
                    base.updated(ov)
                except ParameterError as exc:
                    bad += 1
                    if bad <= 3:
                        probs.append(f"variation {v.name!r} index {i}: {exc}")
                    continue
                out.append(Scenario(v.name, i, self.base, ov))
            if bad > 3:
                probs.append(f"variation {v.name!r}: {bad} of {v.count} draws are invalid")
        if probs:
            raise SpecError(self.path, probs)
        return out


def _rng(seed: int, variation: str, index: int, name: str) -> np.random.Generator:
    words = [seed, zlib.crc32(variation.encode()), index, zlib.crc32(name.encode())]
    return np.random.default_rng(np.random.SeedSequence(words))


def _is_draw(x: Any) -> bool:
    return isinstance(x, dict)


def _check_numbers(xs: Any, n: int | None, what: str) -> str | None:
    if not isinstance(xs, list) or (n is not None and len(xs) != n):
        return f"{what} must be a list of {n} numbers, got {xs!r}"
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
           for x in xs):
        return f"{what} must hold finite numbers, got {xs!r}"
    return None


def check_draw(d: dict, name: str, n_joints: int | None = None) -> str | None:
    """The problem with one draw, or None."""
    kinds = [k for k in d if k in DRAW_KINDS]
    extra = [k for k in d if k not in DRAW_KINDS and k != "round"]
    if len(kinds) != 1 or extra:
        return (f"a draw is one of {', '.join(DRAW_KINDS)} (with an optional 'round'), "
                f"got keys {sorted(d)}")
    kind, arg = kinds[0], d[kinds[0]]
    if "round" in d and (isinstance(d["round"], bool) or not isinstance(d["round"], int)
                         or not 0 <= d["round"] <= 15):
        return f"round must be an integer 0..15, got {d['round']!r}"
    if kind in ("uniform", "normal", "randint"):
        msg = _check_numbers(arg, 2, kind)
        if msg:
            return msg
        a, b = arg
        if kind == "uniform" and not a <= b:
            return f"uniform: [a, b] needs a <= b, got {arg!r}"
        if kind == "normal" and b < 0:
            return f"normal: [mu, sigma] needs sigma >= 0, got {arg!r}"
        if kind == "randint" and (not float(a).is_integer() or not float(b).is_integer()
                                  or a > b):
            return f"randint: [a, b] needs integers a <= b, got {arg!r}"
    elif kind == "choice":
        if not isinstance(arg, list) or not arg:
            return f"choice needs a non-empty list, got {arg!r}"
    else:
        if name != "scenario.p_desired":
            return "target_on_manifold draws scenario.p_desired only"
        if not isinstance(arg, dict) or set(arg) - {"q_center", "q_spread", "joint"} \
                or "q_center" not in arg:
            return ("target_on_manifold: {q_center: [...], q_spread: [...], joint: N} "
                    f"(q_spread, joint optional), got {arg!r}")
        n = n_joints
        for key in ("q_center", "q_spread"):
            if key in arg:
                msg = _check_numbers(arg[key], n, key)
                if msg:
                    return msg
        if "joint" in arg and (not isinstance(arg["joint"], int) or arg["joint"] < 1
                               or (n is not None and arg["joint"] > n)):
            return f"joint must be 1..{n or 'n'}, got {arg['joint']!r}"
    return None


def check_entry(name: str, value: Any, n_joints: int | None = None) -> list[str]:
    """Problems with one `parameter: value-or-draw` entry (``n_joints``: the base arm's,
    the length of every per-joint vector; None: not checked here)."""
    if name not in SPEC_BY_NAME:
        why = REMOVED.get(name, "unknown parameter")
        return [f"{name}: {why}"]
    spec = SPEC_BY_NAME[name]
    if _is_draw(value):
        msg = check_draw(value, name, n_joints)
        return [f"{name}: {msg}"] if msg else []
    if spec.kind == "double[]" and isinstance(value, list):
        probs = []
        length = n_joints if spec.per_joint else spec.length
        if length is not None and len(value) != length:
            probs.append(f"{name}: must have {length} elements, got {len(value)}")
        for j, x in enumerate(value):
            if _is_draw(x):
                msg = check_draw(x, name)
                if msg:
                    probs.append(f"{name}[{j}]: {msg}")
        return probs
    return []


def _sample(d: dict, rng: np.random.Generator, size: int | None) -> Any:
    kind = next(k for k in d if k in DRAW_KINDS)
    a = d[kind]
    if kind == "uniform":
        x = rng.uniform(a[0], a[1], size)
    elif kind == "normal":
        x = rng.normal(a[0], a[1], size)
    elif kind == "randint":
        x = rng.integers(int(a[0]), int(a[1]) + 1, size)
    else:
        idx = rng.integers(0, len(a), size)
        return [a[i] for i in idx] if size is not None else a[int(idx)]
    x = np.asarray(x)
    if "round" in d:
        x = np.round(x, d["round"])
    return x.tolist()


@functools.lru_cache(maxsize=8)
def _kinematics(urdf: str, tool_frame: str, tool_offset: float):
    """The arm's kinematics (payload and friction do not change them): one model each."""
    from ..robot import Robot, RobotConfig
    return Robot(RobotConfig(urdf=urdf, tool_frame=tool_frame, tool_offset=tool_offset))


def _arm(p: Params):
    return _kinematics(p["robot.urdf"], p["robot.tool_frame"], p["robot.tool_offset"])


def configuration_on_manifold(p: Params, arg: dict, rng: np.random.Generator) -> np.ndarray:
    """A q drawn around q_center and moved onto the failed joint's constraint manifold
    h(q) = 0 (eq. 11), inside the joint limits where 20 draws find one.  Where the joint can
    never be vertical it is the nearest found (the re-plan then refuses it, as it should)."""
    from ..replan import project_to_vertical

    robot = _arm(p)
    joint = int(arg.get("joint", p["fault.joint"] or 5)) - 1
    center = np.asarray(arg["q_center"], dtype=float)
    spread = np.asarray(arg.get("q_spread", [0.0] * len(center)), dtype=float)
    n = robot.nv
    if center.shape != (n,) or spread.shape != (n,) or not 0 <= joint < n:
        raise ParameterError("scenario.p_desired", f"target_on_manifold: q_center and q_spread "
                             f"need {n} elements and joint 1..{n} for {p['robot.urdf']}")
    q = center
    for _ in range(20):  # a draw that leaves the joint limits is drawn again
        q = project_to_vertical(robot, center + rng.uniform(-1, 1, len(center)) * spread, joint)
        if robot.within_limits(q):
            break
    return q


def target_on_manifold(p: Params, arg: dict, rng: np.random.Generator) -> list[float]:
    """p^d = f(q) for q from :func:`configuration_on_manifold`: a target reachable with the
    failed joint's axis vertical (rounded to the micrometre, to read well in results)."""
    q = configuration_on_manifold(p, arg, rng)
    return [round(float(x), 6) for x in _arm(p).fk(q)]


def draw_overrides(base: Params, entries: dict[str, Any], seed: int, variation: str,
                   index: int) -> dict[str, Any]:
    """The values of one scenario: fixed entries as written, draws drawn; targets last, as
    they depend on the drawn failed joint and robot."""
    out: dict[str, Any] = {}
    later = {}
    for name, value in entries.items():
        rng = _rng(seed, variation, index, name)
        spec = SPEC_BY_NAME[name]
        if _is_draw(value) and "target_on_manifold" in value:
            later[name] = value
        elif _is_draw(value):
            size = (joint_count(base) if spec.per_joint else spec.length
                    ) if spec.kind == "double[]" else None
            out[name] = _sample(value, rng, size)
        elif spec.kind == "double[]" and isinstance(value, list):
            out[name] = [_sample(x, rng, None) if _is_draw(x) else x for x in value]
        else:
            out[name] = value
    for name, value in later.items():
        p = base.updated(out)
        out[name] = target_on_manifold(p, value["target_on_manifold"],
                                       _rng(seed, variation, index, name))
    return out


def _resolve_base(base: Any, spec_path: str) -> tuple[str | None, str | None]:
    if not isinstance(base, str) or not base:
        return None, f"base: a params file path is required, got {base!r}"
    if os.path.isabs(base):
        cands = [base]
    else:
        cands = [os.path.join(os.path.dirname(os.path.abspath(spec_path)), base),
                 os.path.abspath(base)]
    for c in cands:
        if os.path.isfile(c):
            return os.path.abspath(c), None
    return None, f"base: no such params file {base!r} (looked at {', '.join(cands)})"


def load_spec(path: str, base_override: str | None = None,
              seed_override: int | None = None) -> CampaignSpec:
    """Read and check a spec; every problem is named at once, before anything runs."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except FileNotFoundError:
        raise SpecError(path, ["no such file"]) from None
    except yaml.YAMLError as exc:
        raise SpecError(path, [f"not valid YAML: {exc}"]) from None
    if not isinstance(doc, dict):
        raise SpecError(path, ["expected a mapping with base, seed, variations"])
    probs: list[str] = []
    for k in sorted(set(doc) - {"base", "seed", "params", "variations"}):
        probs.append(f"{k}: unknown key (base, seed, params, variations)")
    base, msg = (os.path.abspath(base_override), None) if base_override else \
        _resolve_base(doc.get("base"), path)
    if base_override and not os.path.isfile(base_override):
        msg = f"--params-file: no such file {base_override!r}"
    if msg:
        probs.append(msg)
    seed = doc.get("seed", 0) if seed_override is None else seed_override
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        probs.append(f"seed: must be an integer >= 0, got {seed!r}")
    n_joints = None
    if not msg:
        try:
            n_joints = joint_count(load(base))
        except ParameterError as exc:
            probs.append(f"base: {exc}")
    common = doc.get("params") or {}
    if not isinstance(common, dict):
        probs.append(f"params: expected a mapping of parameters, got {common!r}")
        common = {}
    for name, value in common.items():
        probs += [f"params: {m}" for m in check_entry(name, value, n_joints)]
    variations = []
    raw = doc.get("variations")
    if not isinstance(raw, list) or not raw:
        probs.append("variations: a non-empty list is required")
        raw = []
    seen = set()
    for j, v in enumerate(raw):
        if not isinstance(v, dict):
            probs.append(f"variations[{j}]: expected a mapping with name, count, params")
            continue
        name = v.get("name")
        where = f"variation {name!r}" if isinstance(name, str) and name else f"variations[{j}]"
        for k in sorted(set(v) - {"name", "count", "params"}):
            probs.append(f"{where}: unknown key {k!r} (name, count, params)")
        if not isinstance(name, str) or not name.strip():
            probs.append(f"{where}: name must be a non-empty string")
        elif name in seen:
            probs.append(f"{where}: name used twice")
        seen.add(name)
        count = v.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            probs.append(f"{where}: count must be an integer >= 1, got {count!r}")
        params = v.get("params") or {}
        if not isinstance(params, dict):
            probs.append(f"{where}: params must be a mapping, got {params!r}")
            params = {}
        for pname, value in params.items():
            probs += [f"{where}: {m}" for m in check_entry(pname, value, n_joints)]
        variations.append(Variation(str(name), count if isinstance(count, int) else 0,
                                    dict(params)))
    if probs:
        raise SpecError(path, probs)
    return CampaignSpec(os.path.abspath(path), base, seed, dict(common), tuple(variations))

