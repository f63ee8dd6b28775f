"""What both nodes share: the scenario from ``--set`` and ROS parameters, the node's own settings, and the
process around a node (ROS arguments, SIGINT / SIGTERM handled by the node itself, a clean stop).

Every scenario key is a ROS parameter of the node under its dotted name (``controller.C1``,
``noise.R``, ``limits.v_max``): given the usual way (``--ros-args -p controller.C1:=2.0``) it overrides
the scenario (after ``--set``), and the result is validated as a scenario file is. A parameter that
is neither a scenario key nor one of the node's settings is refused. Both are read at start-up and
refused at run time (``ros2 param set``) with that reason.
"""

import array
import dataclasses
import math
import signal

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..references import REFERENCE_TYPES
from ..scenario import load_scenario

SECTIONS = ("controller", "filter", "noise", "robot", "disturbance", "faults", "limits")


def scenario_keys(sc):
    """Every key a scenario can have, dotted, with this scenario's value (None where unset)."""
    keys = {name: getattr(sc, name) for name in ("start", "T", "dt", "seed")}
    keys["reference.type"] = sc.reference.type
    for kind in REFERENCE_TYPES.values():  # any reference type's keys, for a reference.type override
        keys.update({f"reference.{f.name}": None for f in dataclasses.fields(kind) if f.init})
    keys.update({f"reference.{f.name}": getattr(sc.reference, f.name) for f in dataclasses.fields(sc.reference) if f.init})
    for section in SECTIONS:
        record = getattr(sc, section)
        keys.update({f"{section}.{f.name}": getattr(record, f.name) for f in dataclasses.fields(record) if f.init})
    return keys


def _as_parameter(value):
    """A scenario value as a ROS parameter value, or ``...`` when ROS cannot hold it (a matrix, an empty list)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return ...


def _from_parameter(value):
    return list(value) if isinstance(value, (array.array, list, tuple)) else value


@dataclasses.dataclass(frozen=True)
class Setting:
    """A node setting (not a scenario key): its default and the rule its value must meet."""

    default: object
    rule: str  # "positive", "nonnegative", "bool" or "name"

    def check(self, name, value):
        if self.rule == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"parameter {name} must be true or false, got {value!r}")
            return value
        if self.rule == "name":
            if not (isinstance(value, str) and value):
                raise ValueError(f"parameter {name} must be a frame name, got {value!r}")
            return value
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not (ok and (value > 0 if self.rule == "positive" else value >= 0)):
            bound = "> 0" if self.rule == "positive" else ">= 0"
            raise ValueError(f"parameter {name} must be a finite number {bound}, got {value!r}")
        return float(value)


def _read_only():
    return ParameterDescriptor(dynamic_typing=True, read_only=True, description="read at start-up")


def configure(node, scenario, overrides, settings):
    """(scenario, settings) of a node created with ``automatically_declare_parameters_from_overrides``.

    The scenario is ``scenario`` with ``overrides`` (``--set``), then the ROS parameters that name its
    keys; ``settings`` maps the node's own parameter names to ``Setting``. Raises ValueError for an
    unknown parameter, a bad setting or a scenario the overrides make invalid.
    """
    base = load_scenario(scenario, overrides)
    keys = scenario_keys(base)
    probe = Node("biotrack_probe", context=node.context, use_global_arguments=False, start_parameter_services=False)
    builtin = set(probe.list_parameters([], 0).names)  # use_sim_time, ...: every node's
    probe.destroy_node()
    given = {name: _from_parameter(node.get_parameter(name).value) for name in node.list_parameters([], 0).names if name not in builtin}
    for name in given:
        if name not in keys and name not in settings:
            raise ValueError(f"parameter {name} is neither a setting of the node ({', '.join(settings)}) "
                             "nor a scenario key (the dotted keys of a scenario file, e.g. controller.C1, noise.R)")
    scenario_overrides = {name: value for name, value in given.items() if name in keys}
    sc = load_scenario(scenario, {**overrides, **scenario_overrides}) if scenario_overrides else base
    values = {name: setting.check(name, given.get(name, setting.default)) for name, setting in settings.items()}
    final = scenario_keys(sc)
    for name in keys:
        value = _as_parameter(final.get(name))
        if name not in given and value is not ...:
            node.declare_parameter(name, value, _read_only())
    for name, setting in settings.items():
        if name not in given:
            node.declare_parameter(name, setting.default, _read_only())
    ours = set(keys) | set(settings)

    def refuse(params):
        changed = [p.name for p in params if p.name in ours]
        if changed:
            return SetParametersResult(successful=False, reason=f"{', '.join(changed)}: read at start-up; restart the node to change it")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(refuse)
    return sc, values


def run(make_node, ros_args):
    """Run the node ``make_node(context)`` until it is done or SIGINT / SIGTERM arrives; then ``node.close()``.

    The signals are the node's, not rclpy's, so that ``close`` can still publish (the tracker's stop).
    Returns the node's exit code (0 on a signal).
    """
    context = rclpy.Context()
    try:
        rclpy.init(args=["biotrack", *ros_args], context=context, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:  # rclpy's RCLError for arguments it cannot parse
        raise ValueError(f"--ros-args: {exc}") from None
    signals = []
    previous = {s: signal.signal(s, lambda signum, frame: signals.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = make_node(context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            while not signals and not node.done and context.ok():
                executor.spin_once(timeout_sec=0.05)
        except BaseException:
            node.close()  # the tracker's stop goes out whatever went wrong
            raise
        return node.close()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
