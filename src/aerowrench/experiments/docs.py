"""The scenario file reference (``docs/scenarios.md``), generated from the pydantic models.

Every table, field, type, default, constraint and allowed value comes from the models in
:mod:`aerowrench.experiments.scenarios`; a field whose model has no ``description`` takes its text
from :data:`NOTES` (a test checks that every field has one or the other, and that the committed
``docs/scenarios.md`` equals what :func:`scenario_reference` gives).

Regenerate: ``python -m aerowrench.experiments.docs docs/scenarios.md`` (``--check`` compares only).
"""

from __future__ import annotations

import math
import sys
import types
import typing
from pathlib import Path

import annotated_types as at
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from .._files import MAX_TOML_BYTES, MAX_TOML_DEPTH
from . import scenarios as s
from .scenarios import MAX_STEPS

__all__ = ["SECTIONS", "NOTES", "scenario_reference", "reachable_models", "main"]

#: (TOML heading, model, text) in the order of the reference
SECTIONS: tuple[tuple[str, type[BaseModel], str], ...] = (
    ("top level", s.Scenario,
     "The file's top level: its name and texts, then one table per part of the run."),
    ("[vehicle]", s.VehicleSpec, "The simulated vehicle: a preset, or a vehicle file."),
    ("[sim]", s.SimSpec,
     "Simulation settings, the estimator and the detectors' false-alarm rate. `seed` is the random "
     "seed of the run (sensor noise and every random draw); `aerowrench run --seed N` replaces it."),
    ("[controller]", s.ControllerSpec,
     "Gains of the geometric tracking controller. A number is used on all three axes; a list is "
     "(x, y, z) (position, velocity) or (roll, pitch, yaw) (attitude, rate)."),
    ("[trajectory] type = \"hover\"", s.HoverSpec, "Hold a point."),
    ("[trajectory] type = \"helix\"", s.HelixSpec,
     "The reference paper's helix: `(r (cos ωt − 1), r sin ωt, −(z0 + c t))` in NED, starting at "
     "the origin's height z0 above it and climbing."),
    ("[trajectory] type = \"lemniscate\"", s.LemniscateSpec,
     "A horizontal figure eight (lemniscate of Gerono) `x = a sin ωt`, `y = (a/2) sin 2ωt`, "
     "`ω = 2π/period`, at constant altitude."),
    ("[trajectory] type = \"waypoints\"", s.WaypointsSpec,
     "Rest-to-rest moves through `points` reached at `times` (quintic segments: zero velocity and "
     "acceleration at each point); the first and last points are held before and after."),
    ("[trajectory] type = \"circle\"", s.CircleSpec,
     "A horizontal circle through `start`, `p = start + (r (cos φ − 1), r sin φ, 0)`, flown for "
     "`duration`, its phase rate rising smoothly to `omega` over the first `ramp` and falling back "
     "to 0 over the last (position, velocity and acceleration continuous); then the point reached is "
     "held. In steady wind the airspeed changes by the circle's speed `radius × omega` around it: "
     "a manoeuvre from which the drag is learnt (`adapt_drag`), before a hover."),
    ("[[disturbance]] type = \"force\"", s.ForceSpec,
     "A force applied at a point of the body: `vector` (fixed) or `random_direction` (drawn), "
     "scaled over time by `profile`."),
    ("[[disturbance]] type = \"torque\"", s.TorqueSpec, "A pure torque, body frame, scaled by `profile`."),
    ("[[disturbance]] type = \"payload\"", s.PayloadSpec,
     "A mass attached at a body point between `start` and `end` (its weight, and the torque of "
     "its offset)."),
    ("[[fault]]", s.FaultSpec,
     "A sensor fault injected into the measurements (the truth is untouched): the observer's validity "
     "layer drops what no sensor can read and coasts over it, and the summary counts the dropped samples."),
    ("profile item type = \"constant\"", s.ConstantP, "Gain `value` at all times."),
    ("profile item type = \"box\"", s.BoxP, "Gain 1 from `start` to `end`, 0 elsewhere."),
    ("profile item type = \"pulse\"", s.PulseP, "A half-sine pulse of peak 1."),
    ("profile item type = \"piecewise\"", s.PiecewiseP,
     "Piecewise-linear gain through (`times`, `values`), held outside."),
    ("profile item type = \"random\"", s.RandomP,
     "Band-limited Gaussian noise between `start` and `end` (seeded)."),
    ("random_direction", s.RandomDirection,
     "A force direction drawn uniformly on the sphere (or the horizontal circle)."),
    ("random_point", s.RandomPoint, "A point of application drawn uniformly in a box."),
    ("[wind]", s.WindSpec,
     "Physical wind on the plant's aerodynamics (a section of its own; without it the air is still)."),
    ("[wind_estimation]", s.WindEstimationSpec,
     "Online wind estimation and the aerodynamic/contact split (needs `[wind]`; `speed = 0` for "
     "calm air)."),
    ("[checks]", s.ChecksSpec,
     "What the run must show for `aerowrench run` to report PASS (a missing check is not applied)."),
    *((("[mismatch]", s.MismatchSpec,
         "The plant against the observer's model: the plant flies a perturbed vehicle and aerodynamics, "
         "the observer and the controller keep the nominal ones. A `[lo, hi]` value is drawn per run."),)
      if hasattr(s, "MismatchSpec") else ()),
    ("[world]", s.WorldSpec,
     "Obstacles of the MuJoCo plant; a `[world]` makes `--plant mujoco` the default."),
    ("[[world.wall]]", s.WallSpec, "A flat wall (a thin box)."),
    ("[[world.pole]]", s.PoleSpec, "A fixed cylinder between two points."),
    ("[[world.rod]]", s.RodSpec, "A cylinder moved through positions at given times (linear in between)."),
    ("[world.cable]", s.CableSpec, "A payload hanging from the vehicle on a cable."),
)

#: descriptions of the fields whose model gives none, ``(model name, field) -> text``
NOTES: dict[tuple[str, str], str] = {
    ("Scenario", "name"): "the scenario's name, shown by `aerowrench list` and in the output",
    ("Scenario", "description"): "one line shown by `aerowrench list`",
    ("Scenario", "paper"): "the reference paper's experiment this reproduces, if any",
    ("Scenario", "tags"): "labels for `aerowrench list` (e.g. `wind`, `contact`, `sweep`)",
    ("Scenario", "vehicle"): "[`[vehicle]`](#vehicle)",
    ("Scenario", "sim"): "[`[sim]`](#sim)",
    ("Scenario", "controller"): "[`[controller]`](#controller)",
    ("Scenario", "trajectory"): "`[trajectory]`, one of the trajectory tables below, chosen by `type`",
    ("Scenario", "disturbance"): "`[[disturbance]]`, any number, each chosen by `type`",
    ("Scenario", "fault"): "`[[fault]]`, any number: sensor faults injected into the measurements",
    ("Scenario", "wind"): "[`[wind]`](#wind); absent: still air",
    ("Scenario", "wind_estimation"): "[`[wind_estimation]`](#wind_estimation); absent: none",
    ("Scenario", "checks"): "[`[checks]`](#checks)",
    ("Scenario", "mismatch"): "[`[mismatch]`](#mismatch); absent: the plant is the model",
    ("MismatchSpec", "seed"): "combined with `[sim].seed` for the draws of this section",
    ("MismatchSpec", "note"): "free text",
    ("Scenario", "world"): "[`[world]`](#world); absent: the built-in plant, no obstacles",
    ("VehicleSpec", "preset"): "vehicle preset (`aerowrench list` names them)",
    ("VehicleSpec", "file"): "a vehicle TOML file (see [vehicle-file.md](vehicle-file.md)); replaces "
        "`preset`",
    ("VehicleSpec", "note"): "free text",
    ("SimSpec", "estimator"): "external-wrench estimator",
    ("SimSpec", "sensors"): "sensor noise preset (`perfect`: none; `realistic`: white noise and per-run "
        "biases)",
    ("SimSpec", "seed"): "random seed of the run: sensor noise, random profiles, directions, points and wind",
    ("SimSpec", "compensate"): "the controller compensates the estimated external wrench",
    ("SimSpec", "k_f"): "1/s: force gain of the estimator (63 % of a step in 1/k_f)",
    ("SimSpec", "k_m"): "1/s: torque gain of the estimator",
    ("SimSpec", "initial_position"): "m, NED: start here instead of the trajectory's first point",
    ("SimSpec", "false_alarm_rate"): "1/s: the chi-square detector's threshold is set for this rate "
        "(1/3600: one per hour)",
    ("SimSpec", "duration"): "s: simulated time",
    ("SimSpec", "dt_physics"): "s: physics step (fixed-step RK4)",
    ("SimSpec", "dt_control"): "s: sensor, observer and controller period (a multiple of `dt_physics`)",
    ("ControllerSpec", "note"): "free text",
    ("HoverSpec", "type"): "selects this trajectory",
    ("HoverSpec", "position"): "m, NED (z = -1: 1 m up)",
    ("HoverSpec", "yaw"): "rad, heading (0: north, positive towards east)",
    ("HelixSpec", "type"): "selects this trajectory",
    ("HelixSpec", "radius"): "m",
    ("HelixSpec", "omega"): "rad/s, ω: angular rate about the vertical axis",
    ("HelixSpec", "z0"): "m, height above the origin at t = 0",
    ("HelixSpec", "climb_rate"): "m/s, c: upward",
    ("HelixSpec", "yaw"): "rad, heading",
    ("LemniscateSpec", "type"): "selects this trajectory",
    ("LemniscateSpec", "a"): "m, half-width of the figure eight",
    ("LemniscateSpec", "period"): "s, one figure eight",
    ("LemniscateSpec", "altitude"): "m above the origin",
    ("LemniscateSpec", "yaw"): "rad, heading",
    ("WaypointsSpec", "type"): "selects this trajectory",
    ("WaypointsSpec", "yaw"): "rad, heading",
    ("CircleSpec", "type"): "selects this trajectory",
    ("ConstantP", "type"): "selects this profile",
    ("ConstantP", "value"): "gain (dimensionless)",
    ("BoxP", "type"): "selects this profile",
    ("BoxP", "start"): "s",
    ("BoxP", "end"): "s (`inf`: to the end of the run)",
    ("PulseP", "type"): "selects this profile",
    ("PulseP", "start"): "s",
    ("PulseP", "width"): "s, the pulse's duration",
    ("PiecewiseP", "type"): "selects this profile",
    ("PiecewiseP", "times"): "s, increasing",
    ("PiecewiseP", "values"): "gains at `times` (as many)",
    ("RandomP", "type"): "selects this profile",
    ("RandomP", "start"): "s",
    ("RandomP", "end"): "s",
    ("RandomP", "mean"): "gain",
    ("RandomP", "std"): "gain, standard deviation",
    ("RandomP", "cutoff_hz"): "Hz, band limit",
    ("RandomP", "seed"): "combined with `[sim].seed` for this draw",
    ("RandomP", "clip"): "[lo, hi]: gains are clipped to it",
    ("RandomDirection", "seed"): "combined with `[sim].seed` for this draw",
    ("RandomDirection", "horizontal"): "draw in the horizontal plane only",
    ("RandomPoint", "seed"): "combined with `[sim].seed` for this draw",
    ("WindSpec", "type"): "constant; Dryden turbulence about the mean; 1-cos gust added to it; sinusoid "
        "about it",
    ("WindSpec", "intensity"): "Dryden intensity: `light`, `moderate`, `severe`, or σ_w in m/s",
    ("WindSpec", "seed"): "combined with `[sim].seed` for the draws of this wind",
    ("WindEstimationSpec", "method"): "wind estimator: from motor power, from the force estimate, the "
        "airspeed MLP, or the fusion EKF",
    ("WindEstimationSpec", "model_rel_force"): "relative error of the model's force, for the filter's noise "
                                               "and the contact test (unset: the model's stated figure, at "
                                               "least 0.05; 0.15 for a model that states none)",
    ("WindEstimationSpec", "power_test"): "also flag contact from the power innovation (off: it fires on "
        "gusts)",
    ("ForceSpec", "type"): "selects this disturbance",
    ("ForceSpec", "kind"): "counted as contact (detections expected) or as wind (must not be detected in "
        "wind mode)",
    ("ForceSpec", "random_direction"): "[`random_direction`](#random_direction): instead of `vector`",
    ("ForceSpec", "random_point"): "[`random_point`](#random_point): instead of `point`",
    ("ForceSpec", "frame"): "`W`: `vector` in the world frame (NED); `B`: in the body frame (FRD)",
    ("ForceSpec", "profile"): "one or more profile items (below); several multiply",
    ("ForceSpec", "note"): "free text",
    ("TorqueSpec", "type"): "selects this disturbance",
    ("TorqueSpec", "kind"): "counted as contact or as wind",
    ("TorqueSpec", "profile"): "one or more profile items (below); several multiply",
    ("TorqueSpec", "note"): "free text",
    ("PayloadSpec", "type"): "selects this disturbance",
    ("PayloadSpec", "start"): "s",
    ("PayloadSpec", "end"): "s",
    ("PayloadSpec", "note"): "free text",
    ("FaultSpec", "note"): "free text",
    ("ChecksSpec", "no_detection_before_onset"): "no contact flagged before the first disturbance",
    ("ChecksSpec", "max_false_alarms"): "most false-alarm events allowed",
    ("WorldSpec", "wall"): "[`[[world.wall]]`](#worldwall)",
    ("WorldSpec", "pole"): "[`[[world.pole]]`](#worldpole)",
    ("WorldSpec", "rod"): "[`[[world.rod]]`](#worldrod)",
    ("WorldSpec", "cable"): "[`[world.cable]`](#worldcable)",
    ("WorldSpec", "integrator"): "MuJoCo's integrator",
    ("WorldSpec", "guards"): "the vehicle has propeller guards (part of its collision hull)",
    ("WorldSpec", "localise"): "run contact localisation on the hull",
    ("WorldSpec", "note"): "free text",
    ("WallSpec", "friction"): "sliding friction coefficient",
    ("PoleSpec", "friction"): "sliding friction coefficient",
    ("RodSpec", "axis"): "the rod's direction, NED",
    ("RodSpec", "friction"): "sliding friction coefficient",
}


def _allowed_extra() -> dict[tuple[str, str], str]:
    """Allowed values that a validator (not the type) enforces, from the live registries."""
    from ..estimation.wrench import ESTIMATORS
    from ..sensors import SENSOR_PRESETS
    from ..vehicle import PRESETS

    return {
        ("VehicleSpec", "preset"): _one_of(PRESETS),
        ("SimSpec", "estimator"): _one_of(ESTIMATORS),
        ("SimSpec", "sensors"): _one_of(SENSOR_PRESETS),
    }


def _one_of(values) -> str:
    return ", ".join(f"`{v}`" for v in values)


def _model_of(tp) -> type[BaseModel] | None:
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _strip(tp):
    """``Annotated[X, ...]`` → X."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _type_name(tp) -> str:
    tp = _strip(tp)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is type(None):
        return "none"
    if origin in (typing.Union, types.UnionType):
        parts = [_type_name(a) for a in args if a is not type(None)]
        models = [a for a in args if _model_of(_strip(a))]
        if models and len(models) == len(args) - (type(None) in args):
            return "table"
        return " or ".join(dict.fromkeys(parts))
    if origin is typing.Literal:
        return "string"
    if origin is tuple:
        if len(args) == 3 and all(a is float for a in args):
            return "[x, y, z] numbers"
        if len(args) == 2 and all(a is float for a in args):
            return "[lo, hi] numbers"
        return f"list of {len(args)}"
    if origin is list:
        inner = _strip(args[0])
        if typing.get_origin(inner) in (typing.Union, types.UnionType) or _model_of(inner):
            return "array of tables"
        return f"list of {_type_name(inner)}"
    if _model_of(tp):
        return "table"
    return {float: "number", int: "integer", str: "string", bool: "boolean"}.get(tp, getattr(tp, "__name__",
                                                                                              str(tp)))


def _literals(tp) -> list[str]:
    tp = _strip(tp)
    if typing.get_origin(tp) is typing.Literal:
        return [str(a) for a in typing.get_args(tp)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [v for a in typing.get_args(tp) for v in _literals(a)]
    return []


def _toml(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "`true`" if v else "`false`"
    if isinstance(v, float):
        if math.isinf(v):
            return "`inf`" if v > 0 else "`-inf`"
        return f"`{v:.10g}`"
    if isinstance(v, int):
        return f"`{v}`"
    if isinstance(v, str):
        return f'`"{v}"`' if v else '`""`'
    if isinstance(v, tuple | list):
        if not v:
            return "`[]`"
        return "`[" + ", ".join(_toml(x).strip("`") for x in v) + "]`"
    if isinstance(v, BaseModel):
        kind = getattr(v, "type", None)
        return f'`type = "{kind}"`, its defaults' if isinstance(kind, str) else "(its defaults)"
    return f"`{v}`"


def _constraints(info) -> str:
    out = []
    for m in info.metadata:
        for cls, attr, sym in ((at.Gt, "gt", ">"), (at.Ge, "ge", "≥"), (at.Lt, "lt", "<"),
                               (at.Le, "le", "≤")):
            if isinstance(m, cls):
                bound = getattr(m, attr)
                out.append(f"{sym} {bound:.10g}" if isinstance(bound, float) else f"{sym} {bound}")
        unit = "character" if _strip(info.annotation) is str else "item"
        if isinstance(m, at.MinLen):
            out.append(f"at least {m.min_length} {unit}{'s' if m.min_length > 1 else ''}")
        if isinstance(m, at.MaxLen):
            out.append(f"at most {m.max_length} {unit}s")
    return ", ".join(out)


#: defaults that the loader supplies, not the model, ``(model name, field) -> text``
LOADER_DEFAULTS: dict[tuple[str, str], str] = {
    ("Scenario", "name"): "the file name without `.toml`",
}


def _default(info, key: tuple[str, str] = ("", "")) -> str:
    if key in LOADER_DEFAULTS:
        return LOADER_DEFAULTS[key]
    if info.is_required():
        return "required"
    d = info.default
    if d is PydanticUndefined:
        d = info.default_factory()
    return _toml(d)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _rows(model: type[BaseModel]) -> list[str]:
    allowed_extra = _allowed_extra()
    rows = []
    for name, info in model.model_fields.items():
        desc = NOTES.get((model.__name__, name)) or info.description or ""
        allowed = [f"`{v}`" for v in _literals(info.annotation)]
        if (model.__name__, name) in allowed_extra:
            allowed = [allowed_extra[(model.__name__, name)]]
        limits = _constraints(info)
        values = "; ".join(x for x in (", ".join(allowed), limits) if x)
        default = _default(info, (model.__name__, name))
        rows.append(f"| `{name}` | {_type_name(info.annotation)} | {default} | "
                    f"{_cell(values) or '—'} | {_cell(desc)} |")
    return rows


def reachable_models(root: type[BaseModel] = s.Scenario) -> set[type[BaseModel]]:
    """Every model a scenario file can contain, found by walking the field types from ``root``."""
    seen: set[type[BaseModel]] = set()

    def walk(tp):
        tp = _strip(tp)
        m = _model_of(tp)
        if m is not None:
            if m not in seen:
                seen.add(m)
                for f in m.model_fields.values():
                    walk(f.annotation)
            return
        for a in typing.get_args(tp):
            walk(a)

    walk(root)
    return seen


def scenario_reference() -> str:
    """The text of ``docs/scenarios.md``."""
    lines = [
        "# Scenario files",
        "",
        "<!-- generated by `python -m aerowrench.experiments.docs docs/scenarios.md` from the models in "
        "src/aerowrench/experiments/scenarios.py; do not edit by hand -->",
        "",
        "A scenario is a TOML file that says what to simulate: the vehicle, the simulation settings, the "
        "reference trajectory, the disturbances, the wind, the obstacles (MuJoCo plant) and the checks "
        "its run must pass. `aerowrench run FILE.toml` runs one (`aerowrench run NAME` runs a shipped one; "
        "`aerowrench list` lists them, and their files are examples of every section).",
        "",
        "Rules for every field:",
        "",
        "- Units are SI and fixed per field (the *meaning* column gives them). A value given as a string "
        "with a unit, such as `\"5 N\"`, is refused; give the plain number.",
        "- Frames: world NED (x north, y east, z down: height is negative z), body FRD (x forward, "
        "y right, z down); see [conventions.md](conventions.md).",
        "- An unknown field, a wrong type, a value outside its limits, a boolean where a number "
        "belongs, NaN or infinity (except where `inf` is the default) is an error that names the field; "
        "`aerowrench` prints it and exits with status 2.",
        "- A field written `[lo, hi]` where a number is also allowed (wind speed, force magnitude) is "
        "drawn uniformly from that range with the run's random seed (`[sim].seed`, or `--seed`). Each "
        "random element combines its own `seed` field with the run's seed, so two elements do not share "
        "draws.",
        "- A *vector* is `[x, y, z]`; *required* fields have no default.",
        f"- Limits: the file is UTF-8 text of at most {MAX_TOML_BYTES:,} bytes, nested at most "
        f"{MAX_TOML_DEPTH} tables deep; a run has at most {MAX_STEPS:.0e} physics steps "
        "(`duration / dt_physics`); names are 1-200 characters.",
        "",
        "A minimal file:",
        "",
        "```toml",
        'name = "push"',
        "",
        "[sim]",
        "duration = 10.0",
        "",
        "[trajectory]",
        'type = "hover"',
        "position = [0.0, 0.0, -1.0]",
        "",
        "[[disturbance]]",
        'type = "force"',
        "vector = [2.0, 0.0, 0.0]          # N, world frame",
        "point = [0.0, 0.1, 0.0]           # m, body frame",
        'profile = [{ type = "box", start = 3.0, end = 6.0 }]',
        "```",
        "",
        "Columns: *type* as written in TOML; *default* when the field is absent; *values* the allowed "
        "values and limits; *meaning* with the unit.",
        "",
    ]
    listed = {m for _, m, _ in SECTIONS}
    extra = [(f"{m.__name__}", m, (m.__doc__ or "").strip().split("\n")[0])
             for m in sorted(reachable_models() - listed, key=lambda m: m.__name__)]
    for heading, model, text in (*SECTIONS, *extra):
        lines += [f"## {heading}", "", text, "",
                  "| field | type | default | values | meaning |", "|---|---|---|---|---|",
                  *_rows(model), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m aerowrench.experiments.docs [--check] PATH``: write (or compare) the reference."""
    argv = sys.argv[1:] if argv is None else argv
    check = "--check" in argv
    paths = [a for a in argv if a != "--check"]
    if len(paths) != 1:
        print("usage: python -m aerowrench.experiments.docs [--check] docs/scenarios.md", file=sys.stderr)
        return 2
    path = Path(paths[0])
    text = scenario_reference()
    if check:
        same = path.is_file() and path.read_text(encoding="utf-8") == text
        print(f"{path}: {'up to date' if same else 'differs from the models: regenerate it'}")
        return 0 if same else 1
    from ..atomic import write_text

    write_text(path, text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
