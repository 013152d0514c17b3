"""ROS parameters of the balloon_sim node: their specs, defaults, checks and the SimConfig mapping.

Every field of the solver's ``SimConfig`` is a ROS parameter named ``section.field``
(``solver.iterations``, ``gas.species``, ``forces.gravity`` ...), with the solver's own default,
except the demo scene (``mesh.path: icosphere:4``, ``mesh.size: 0.12`` m, ``gas.species: helium``).
Next to them are the node's own parameters (``NODE_PARAMS``).

When a parameter takes effect:

* read-only (``mesh.size``, ``mesh.fill_holes``, ``solver.device``, ``solver.cuda_graph``, ``record``): only at start-up
  (``--ros-args -p name:=value`` or a params file); they need a new mesh/device/bag.
  Setting them at runtime is refused with "read-only".
* ``forces.wind`` and every node parameter: immediately.
* every other solver parameter: validated immediately, applied at the next ``reset`` (the solver
  is rebuilt with the new configuration on the same mesh; it cannot change mid-flight).

Everything here is pure Python (no node needed), so it is unit-testable:
``specs()``, ``default_values()``, ``sim_config_from_values()``, ``check_values()``,
``check_update()``, ``params_yaml()``.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import re
from dataclasses import dataclass
from typing import Any

import yaml

from solver import config as solver_config
from solver.config import ConfigError, SimConfig

NODE_NAME = 'balloon_sim'

# The demo scene: a round helium party balloon, 12 cm across when slack.
SCENE_DEFAULTS: dict[str, Any] = {
    'mesh.path': 'icosphere:4',
    'mesh.size': 0.12,
    'gas.species': 'helium',
}

# Solver parameters that need a new mesh / device (a restart of the node).
READ_ONLY_SIM = {'mesh.size', 'mesh.fill_holes', 'solver.device', 'solver.cuda_graph'}
# Solver parameters applied immediately (not at the next reset). mesh.path: another mesh of the
# same shape (e.g. another resolution); the running balloon's gas, pose and momentum carry over.
LIVE_SIM = {'forces.wind', 'mesh.path'}

# Inclusive bounds advertised in the descriptors (rclpy enforces them).  They are a superset of
# what SimConfig.validate() accepts, which decides the open ends (e.g. dt > 0).
SIM_RANGES: dict[str, tuple[float, float]] = {
    'mesh.size': (0.0, 100.0),
    'shell.mass': (0.0, 100.0),
    'shell.prestrain': (0.0, 0.5),
    'shell.min_area_passes': (1, 2),
    'gas.temperature': (0.0, 10000.0),
    'gas.excess_pressure': (0.0, 1.0e6),
    'gas.initial_excess_pressure': (0.0, 1.0e6),
    'outlet.area': (0.0, 1.0),
    'outlet.discharge_coefficient': (0.0, 1.0),
    'forces.drag_coefficient': (0.0, 10.0),
    'solver.dt': (0.0, 1.0),
    'solver.substeps': (1, 1000),
    'solver.iterations': (1, 1000),
    'solver.relaxation': (0.0, 2.0),
}

MESH_COLOR_MODES = ('stretch', 'normal')

# What a parameter means where solver/config.py's comment gives only its unit.
SIM_MEANING: dict[str, str] = {
    'gas.temperature': 'gas temperature (isothermal)',
    'gas.ambient_pressure': 'ambient air pressure',
    'forces.buoyancy': 'apply the buoyancy of the displaced air',
    'solver.substeps': 'substeps per frame',
    'solver.iterations': 'constraint iterations per substep',
}


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any  # bool, int, float, str or list[float]
    description: str
    read_only: bool = False
    range: tuple | None = None  # inclusive (lo, hi); int bounds -> IntegerRange
    additional_constraints: str = ''
    sim: bool = False  # maps to SimConfig (section.field)
    live: bool = True  # takes effect at once (else at the next reset)


NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('frame_id', 'world', 'World frame (z up, REP 103) of pose, twist, markers, mesh.',
              additional_constraints='non-empty, differs from child_frame_id'),
    ParamSpec('child_frame_id', 'balloon',
              'Body frame of the balloon (origin at the CoM, rotates with it): frame of the '
              'pressure reading and of outlet / outlet_direction commands.',
              additional_constraints='non-empty, differs from frame_id'),
    ParamSpec('publish_rate', 30.0, 'Hz of sim time: pose, twist, pressure, volume, markers.',
              range=(0.0, 1000.0), additional_constraints='> 0'),
    ParamSpec('mesh_rate', 10.0, 'Hz of sim time for the mesh marker (0 = off).',
              range=(0.0, 1000.0)),
    ParamSpec('real_time_factor', 1.0,
              'Sim seconds per wall second (0 = as fast as possible).', range=(0.0, 1000.0)),
    ParamSpec('duration', 0.0,
              'Sim seconds after which the node exits with status 0 (0 = run forever); '
              'counted from the last reset.', range=(0.0, 1.0e9)),
    ParamSpec('record', '',
              "Bag directory to record every published topic and every received command to "
              "(rosbag2 MCAP; '' = off). Must not hold a bag already.", read_only=True),
    ParamSpec('display_mesh', '',
              "Mesh shown in the mesh marker, carried on the simulated surface: a file or "
              "'icosphere:N', scaled like mesh.path ('' = the simulated mesh itself). A coarse one "
              "keeps the marker small for a fine simulation.", read_only=True),
    ParamSpec('mesh_colors', True, 'Per-vertex colours on the mesh marker (see mesh_color_mode); '
              'false = one flat colour.'),
    ParamSpec('mesh_color_mode', 'stretch',
              "'stretch': rubber area stretch vs the slack mesh, blue (1x) to red (>= "
              "mesh_stretch_max); 'normal': RGB = (n + 1) / 2 of the vertex normal.",
              additional_constraints="'stretch' or 'normal'"),
    ParamSpec('mesh_stretch_max', 6.0, 'Areal stretch shown as full red (mesh_color_mode stretch).',
              range=(1.0, 1000.0), additional_constraints='> 1'),
    ParamSpec('trail_length', 300, 'CoM trail: most points kept (one per publish; 0 = off).',
              range=(0, 100000)),
    ParamSpec('thrust_scale', 1.0, 'Thrust arrow length per newton (m/N).', range=(0.0, 1000.0)),
)

_COMMENT = re.compile(r'^\s+(\w+)\s*:[^=]*=.*?#\s?(.*)$')
_CONTINUATION = re.compile(r'^\s+#\s*(.*)$')


def _field_comments(cls) -> dict[str, str]:
    """The '# unit, meaning' comments of a SimConfig section class, read from its source."""
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    out, last = {}, None
    for line in lines:
        m = _COMMENT.match(line)
        if m:
            last = m.group(1)
            out[last] = m.group(2).strip()
        elif last and (m := _CONTINUATION.match(line)):
            out[last] += ' ' + m.group(1).strip()
        else:
            last = None
    return out


def _ros_value(value: Any) -> Any:
    return [float(c) for c in value] if isinstance(value, (tuple, list)) else value


def sim_specs() -> list[ParamSpec]:
    """One spec per SimConfig field (follows the solver when it gains fields)."""
    cfg = SimConfig()
    out = []
    for section in dataclasses.fields(SimConfig):
        obj = getattr(cfg, section.name)
        comments = _field_comments(type(obj))
        for f in dataclasses.fields(obj):
            name = f'{section.name}.{f.name}'
            default = _ros_value(SCENE_DEFAULTS.get(name, getattr(obj, f.name)))
            desc = ', '.join(d for d in (SIM_MEANING.get(name), comments.get(f.name)) if d) \
                or f'SimConfig {name}'
            read_only = name in READ_ONLY_SIM
            live = name in LIVE_SIM
            when = ('read-only: set at start-up' if read_only else
                    'applied at once' if live else 'applied at the next reset')
            rng = SIM_RANGES.get(name)
            if rng is not None and isinstance(default, bool):
                rng = None
            if rng is not None and isinstance(default, int) and not isinstance(default, bool):
                rng = (int(rng[0]), int(rng[1]))
            out.append(ParamSpec(name, default, f'{desc} [{when}]', read_only=read_only, range=rng,
                                 additional_constraints='checked by solver SimConfig.validate()',
                                 sim=True, live=live or read_only))
    return out


def specs() -> list[ParamSpec]:
    """All parameters of the node: solver ones first, then the node's own."""
    return sim_specs() + list(NODE_PARAMS)


def spec_map() -> dict[str, ParamSpec]:
    return {s.name: s for s in specs()}


def default_values() -> dict[str, Any]:
    return {s.name: s.default for s in specs()}


def normalise(value: Any) -> Any:
    """rclpy hands double arrays back as array.array / numpy; make them plain lists."""
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    try:
        return [float(c) for c in value]
    except TypeError:
        return value


def sim_dict(values: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Flat {'section.field': v} (solver keys only) -> SimConfig.from_dict() input."""
    nested: dict[str, dict[str, Any]] = {}
    sim_names = {s.name for s in sim_specs()}
    for name, value in values.items():
        if name in sim_names:
            section, key = name.split('.', 1)
            nested.setdefault(section, {})[key] = normalise(value)
    return nested


def sim_config_from_values(values: dict[str, Any]) -> SimConfig:
    """SimConfig from flat parameter values (raises ConfigError with the solver's reason)."""
    return SimConfig.from_dict(sim_dict(values))


def _check_frame(name: str, value: Any) -> str | None:
    if not isinstance(value, str) or not value.strip():
        return f'{name} must be a non-empty frame name, got {value!r}'
    if value.startswith('/') or ' ' in value:
        return f'{name} must be a tf2 frame name without leading "/" or spaces, got {value!r}'
    return None


def check_node_values(values: dict[str, Any]) -> str | None:
    """Checks of the node's own parameters beyond their descriptor ranges; None if fine."""
    def finite(name, lo, lo_open=False):
        v = values[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
                (v <= lo if lo_open else v < lo):
            return f"{name} must be {'>' if lo_open else '>='} {lo} and finite, got {v!r}"
        return None

    for reason in (_check_frame('frame_id', values['frame_id']),
                   _check_frame('child_frame_id', values['child_frame_id']),
                   finite('publish_rate', 0.0, lo_open=True),
                   finite('mesh_rate', 0.0),
                   finite('real_time_factor', 0.0),
                   finite('duration', 0.0),
                   finite('thrust_scale', 0.0),
                   finite('mesh_stretch_max', 1.0, lo_open=True)):
        if reason:
            return reason
    if values['frame_id'] == values['child_frame_id']:
        return f"frame_id and child_frame_id must differ (both {values['frame_id']!r})"
    if values['mesh_color_mode'] not in MESH_COLOR_MODES:
        return (f"mesh_color_mode must be one of {', '.join(MESH_COLOR_MODES)}, "
                f"got {values['mesh_color_mode']!r}")
    if not isinstance(values['trail_length'], int) or values['trail_length'] < 0:
        return f"trail_length must be an integer >= 0, got {values['trail_length']!r}"
    return None


def check_values(values: dict[str, Any]) -> str | None:
    """Full check of a complete set of values: the node's checks, then the solver's."""
    reason = check_node_values(values)
    if reason:
        return reason
    try:
        sim_config_from_values(values)
    except ConfigError as e:
        return str(e)
    return None


def check_update(current: dict[str, Any], changes: dict[str, Any], *,
                 at_runtime: bool = True) -> str | None:
    """Reason to refuse ``changes`` on top of ``current`` (None = accept).

    Unknown names and read-only parameters (at runtime) are refused; then the merged set is
    checked as a whole, so a reason names the offending parameter and its constraint.
    """
    known = spec_map()
    for name in changes:
        if name == 'use_sim_time':
            continue
        spec = known.get(name)
        if spec is None:
            return f'unknown parameter {name!r}'
        if at_runtime and spec.read_only:
            return f'{name} is read-only (set it at start-up; it needs a restart)'
    merged = {**current, **{k: normalise(v) for k, v in changes.items() if k in known}}
    return check_values(merged)


def nested_params(values: dict[str, Any]) -> dict[str, Any]:
    """Flat values -> nested mapping as in a params file (dots become sub-mappings)."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        node = out
        *parents, leaf = name.split('.')
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = normalise(value)
    return out


def _scalar(value: Any) -> str:
    if isinstance(value, list):
        return '[' + ', '.join(_scalar(v) for v in value) + ']'
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix('...').strip()


def values_from_params_yaml(text: str) -> dict[str, Any]:
    """The inverse of params_yaml: a params file (``node: ros__parameters: {nested}``) as flat
    {'section.field': value}. ValueError if it is not one."""
    try:
        doc = yaml.safe_load(text)
        (node,) = doc.values() if isinstance(doc, dict) and len(doc) == 1 else (doc,)
        params = node['ros__parameters']
    except Exception as e:  # yaml errors, wrong shape: one clear message
        raise ValueError(str(e) or type(e).__name__) from None
    flat: dict[str, Any] = {}

    def walk(prefix, d):
        for k, v in d.items():
            name = f'{prefix}.{k}' if prefix else str(k)
            if isinstance(v, dict):
                walk(name, v)
            else:
                flat[name] = v
    walk('', params)
    return flat


def params_yaml(values: dict[str, Any], node_name: str = NODE_NAME, comments: bool = False) -> str:
    """A ROS 2 params file (``node: ros__parameters: ...``) holding ``values`` (block style,
    arrays inline; with ``comments`` each line carries the parameter's description)."""
    known = spec_map()
    lines = [f'{node_name}:', '  ros__parameters:']
    sections: dict[str, list[tuple[str, str]]] = {}
    for name, value in values.items():
        section, _, leaf = name.rpartition('.')
        sections.setdefault(section, []).append((leaf, name))
    for section, items in sorted(sections.items(), key=lambda kv: kv[0] != ''):  # node's first
        indent = '    '
        if section:
            lines.append(f'{indent}{section}:')
            indent += '  '
        for leaf, name in items:
            line = f'{indent}{leaf}: {_scalar(normalise(values[name]))}'
            if comments and name in known:
                line = f'{line}  # {known[name].description}'
            lines.append(line)
    return '\n'.join(lines) + '\n'


def config_comments() -> str:
    """Where the solver parameters' meaning is documented (for the params file header)."""
    return inspect.getsourcefile(solver_config) or 'solver/config.py'


# ---- rclpy glue (imports rclpy lazily so the pure functions above stay importable) --------------
def descriptor(spec: ParamSpec):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    d = ParameterDescriptor(name=spec.name, description=spec.description, read_only=spec.read_only,
                            additional_constraints=spec.additional_constraints)
    if spec.range is not None:
        lo, hi = spec.range
        if isinstance(spec.default, int) and not isinstance(spec.default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif isinstance(spec.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
    return d


def declare_all(node) -> dict[str, Any]:
    """Declare every parameter on ``node``; returns {name: value} (overrides applied).

    Raises rclpy's parameter exceptions (wrong type / out of range) or ConfigError (a
    combination the solver refuses) -- the node's main() turns them into one clear line."""
    values = {}
    for spec in specs():
        p = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        values[spec.name] = normalise(p.value)
    reason = check_values(values)
    if reason:
        raise ConfigError(reason)
    return values


PARAMS_FILE_HEADER = """\
# Parameters of the balloon_sim node with their defaults, generated by
#   python -m balloon_sim_ros.params --write config/default.yaml
# (the solver's SimConfig defaults, except the demo scene: a 12 cm slack helium balloon,
# icosphere:4).  Use:
#   ros2 run balloon_sim_ros balloon_sim --ros-args --params-file config/default.yaml
#   python -m balloon_sim_ros.node --ros-args --params-file config/default.yaml -p record:=out/bag
# Solver parameters are "section.field" (nested here); units and meaning are in each comment and
# in solver/config.py.  [read-only]: start-up only; [applied at the next reset]: validated when
# set, used after the next call of the reset service.
"""


def main(argv=None) -> int:
    """Print (or --write) the defaults params file; --table prints the README parameter table."""
    import argparse
    ap = argparse.ArgumentParser(prog='python -m balloon_sim_ros.params', description=main.__doc__)
    ap.add_argument('--write', metavar='PATH', help='write the params file here (e.g. config/default.yaml)')
    ap.add_argument('--table', action='store_true', help='print a markdown table of the parameters')
    opts = ap.parse_args(argv)
    if opts.table:
        print('| parameter | default | when | meaning |')
        print('|---|---|---|---|')
        for s in specs():
            when = 'start-up (read-only)' if s.read_only else ('live' if s.live else 'next reset')
            desc = re.sub(r' \[(read-only: set at start-up|applied at once|applied at the next reset)\]$',
                          '', s.description).replace('|', '\\|')
            print(f'| `{s.name}` | `{_scalar(s.default)}` | {when} | {desc} |')
        return 0
    text = PARAMS_FILE_HEADER + params_yaml(default_values(), comments=True)
    if opts.write:
        with open(opts.write, 'w') as f:
            f.write(text)
    else:
        print(text, end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
