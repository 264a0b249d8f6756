"""Calls of a robot's or simulator's services by any importable service type, with the
request given in the YAML as field values::

    reset: {service: /reset_simulation, type: simulation_interfaces/srv/ResetSimulation,
            request: {scope: 255}}
    step:  {service: /step_simulation, type: simulation_interfaces/srv/StepSimulation,
            request: {steps: 10}}
    pause: {service: /set_simulation_state,
            type: simulation_interfaces/srv/SetSimulationState,
            request: {state: {state: 2}}}

So the real ``simulation_interfaces`` types (Isaac Sim, Gazebo's ros_gz), Gazebo's
``ros_gz_interfaces/srv/ControlWorld`` and ``std_srvs`` Empty, Trigger and SetBool all work.
An answer fails when it says so: ``result.result`` other than RESULT_OK (1) in
simulation_interfaces' ``Result``, or ``success: false`` (std_srvs, ControlWorld).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rpe_graph.messages import msg_class

from .errors import TopicError

RESULT_OK = 1     # simulation_interfaces/msg/Result.RESULT_OK


@dataclass
class ServiceSpec:
    name: str
    type: str
    request: dict = field(default_factory=dict)

    def build_request(self, srv_cls):
        """The request message with the YAML's field values; ValueError on a field the
        type does not have or a value it does not take."""
        req = srv_cls.Request()
        _assign(req, self.request, f'{self.type} request')
        return req


def parse_service(d, key: str, default_type: str | None, where: str) -> ServiceSpec:
    """A ``{service, type, request}`` mapping under ``key``, its request checked against the
    type (which must be importable here: the env calls the service with it)."""
    if not isinstance(d, dict) or not d.get('service'):
        raise ValueError(f'{where}: {key} needs service (a name) and type')
    type_name = d.get('type', default_type)
    if not isinstance(type_name, str) or type_name.count('/') != 2 or '/srv/' not in type_name:
        raise ValueError(f'{where}: {key} type must be a service type like '
                         f'pkg/srv/Name, got {type_name!r}')
    request = d.get('request') or {}
    if not isinstance(request, dict):
        raise ValueError(f'{where}: {key} request must be a mapping of field values')
    spec = ServiceSpec(str(d['service']), type_name, dict(request))
    try:
        srv_cls = msg_class(type_name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ValueError(f'{where}: {key} type {type_name} cannot be imported here '
                         f'({exc}): is its package installed and sourced?') from None
    try:
        spec.build_request(srv_cls)
    except ValueError as exc:
        raise ValueError(f'{where}: {key}: {exc}') from None
    return spec


def _assign(msg, values: dict, where: str) -> None:
    """Set the fields of ``msg`` from ``values``, each checked against the field's own kind
    (rclpy checks field types only when ROS_PYTHON_CHECK_FIELDS is set)."""
    for name, value in values.items():
        name = str(name)
        if name.startswith('_') or name not in msg.get_fields_and_field_types():
            raise ValueError(f'{where} has no field {name!r}')
        kind = msg.get_fields_and_field_types()[name]
        if isinstance(value, dict):
            if '/' not in kind or kind.startswith('sequence'):
                raise ValueError(f'{where}.{name} is {kind}, not a message: {value!r} is not '
                                 f'accepted')
            _assign(getattr(msg, name), value, f'{where}.{name}')
            continue
        if not _fits(kind, value):
            raise ValueError(f'{where}.{name}: {value!r} is not accepted (the field is {kind})')
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise ValueError(f'{where}.{name}: {value!r} is not accepted ({exc})') from None


def _fits(kind: str, value) -> bool:
    """Whether ``value`` (from YAML) fits a field of the ROS type ``kind``."""
    if isinstance(value, bool) or kind == 'boolean':
        return kind == 'boolean' and isinstance(value, bool)
    if 'int' in kind and '/' not in kind and not kind.startswith('sequence'):
        return isinstance(value, int) and (value >= 0 or not kind.startswith('uint'))
    if kind in ('float', 'double'):
        return isinstance(value, (int, float))
    if 'string' in kind and not kind.startswith('sequence'):
        return isinstance(value, str)
    if kind.startswith('sequence') or '[' in kind:
        return isinstance(value, (list, tuple))
    return False


def failure(response) -> str | None:
    """Why ``response`` says the call failed, or None when it did not."""
    result = getattr(response, 'result', None)
    if result is not None and hasattr(result, 'result'):
        if int(result.result) != RESULT_OK:
            return f'result {int(result.result)}: {getattr(result, "error_message", "")}'
        return None
    if hasattr(response, 'success') and not response.success:
        return f'success false: {getattr(response, "message", "")}'
    return None


def check_answer(spec: ServiceSpec, response, what: str) -> None:
    why = failure(response)
    if why is not None:
        raise TopicError(f'{what} service {spec.name} ({spec.type}) failed: {why}')
