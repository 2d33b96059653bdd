"""
Parameter declaration with descriptors; defaults come from the shipped files.

Every node declares its parameters through :class:`ParameterSet`.  Numbers are not
repeated here: the default of a key present in ``config/paper.yaml`` +
``config/corrections.yaml`` (section ``/**``) is read from those files through
:mod:`wmr_formation_ros.core.config`; keys without a shipped default (the
formation, the leader, the initial poses, ``robots``) are required.  The
:class:`ParameterSet` keeps a flat dotted ``view`` dict, the form the core
builders take.
"""

from dataclasses import dataclass
import functools
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter

from ..core.config import load_parameter_files, variant_files, WILDCARD

T = Parameter.Type
BIG = sys.float_info.max
POSITIVE = (0.0, BIG)  # strict positivity is checked by the core builders
SIGNS = (-1.0, 1.0)


@dataclass(frozen=True)
class Spec:
    """
    How one parameter is declared.

    ``ptype`` is inferred from the shipped default when ``None``; ``bounds`` is a
    ``(low, high)`` pair for numeric scalars; ``default`` overrides the shipped
    value (only for node-specific keys that the shipped files do not hold);
    ``required`` declares the parameter without default.
    """

    description: str
    ptype: object = None
    bounds: tuple = None
    read_only: bool = False
    default: object = None
    required: bool = False
    constraints: str = ''


DESCRIPTIONS = {
    'world_frame': 'frame_id of poses and references (REP 105 world frame)',
    'control_period': 's, controller sampling time T_c (lockstep step)',
    'voltage_limit': 'V, per-wheel actuator saturation |u_a| <= limit',
    'robot.b': 'm, half the distance between the driving wheels',
    'robot.d': 'm, centre of mass P_c to axle midpoint P_0',
    'robot.m_c': 'kg, platform mass without wheels and rotors',
    'robot.m_w': 'kg, one wheel plus its rotor',
    'robot.I_c': 'kg m^2, platform inertia about the vertical through P_c',
    'robot.I_m': 'kg m^2, wheel + rotor inertia about a wheel diameter',
    'robot.r': 'm, wheel radius',
    'robot.n': 'gear ratio',
    'robot.R_a': 'ohm, armature resistance',
    'robot.L_a': 'H, armature inductance (neglected by the model)',
    'robot.K_b': 'V s/rad, back-EMF constant',
    'robot.K_tau': 'N m/A, motor torque constant',
    'plant.integrator': 'plant integrator: rk4 | euler',
    'plant.dt': 's, plant integration step under the zero-order hold',
    'plant.force_map': 'map of friction/disturbance into the model: derived | printed | direct',
    'plant.friction_viscous': 'N s/m, viscous friction coefficient of eq. (57)',
    'plant.friction_coulomb': 'N, Coulomb friction coefficient of eq. (57)',
    'plant.disturbance_amplitude': 'amplitude of the disturbance eq. (58)',
    'plant.disturbance_frequency': 'rad/s, frequency of the disturbance eq. (58)',
    'sensor.position_noise_std': 'm, standard deviation of the x, y measurement noise',
    'sensor.heading_noise_std': 'rad, standard deviation of the heading noise',
    'sensor.seed': 'seed of the pose sensor noise generator',
    'observer.discretization': 'high-gain observer update: exact | euler',
    'observer.initialization': 'observer start: zero | first_measurement',
    'observer.velocity_limit': 'm/s, saturation of the observer rate estimate; 0 = none',
    'rbf.centers': 'RBF node centres (one scalar per node, repeated in 5 coordinates)',
    'rbf.widths': 'RBF node widths, one per node, positive',
    'rbf.input': 'network input: paper (x, y, phi, v1, v2) | body_velocity (v1, v2; body frame)',
    'rbf.linear_centers': 'm/s, body_velocity grid: centres in v1',
    'rbf.angular_centers': 'rad/s, body_velocity grid: centres in v2',
    'rbf.linear_width': 'm/s, body_velocity grid: width in v1',
    'rbf.angular_width': 'rad/s, body_velocity grid: width in v2',
    'controller': 'control law: proposed | comparison',
    'formation.rho': 'm, formation distance rho of this follower (> 0)',
    'formation.theta': 'rad, formation angle theta of this follower (|theta| < pi/2)',
}
_LAW = {
    'delta': 'high-gain observer parameter delta (> 0)',
    'gamma_1': 'observer polynomial coefficient gamma_1 (> 0)',
    'k_p': 'diag(k_p) outer-loop gain, 2 values (> 0)',
    'lambda_p': 'diag(Lambda_p) sliding gain, 2 values (> 0)',
    'gamma_w': 'NN adaptation gains gamma_W1, gamma_W2 (> 0)',
    'sigma_w': 'NN sigma-modification, 2 values (>= 0)',
    'gamma_alpha': 'robust-term adaptation gain (>= 0)',
    'omega': 'robust-term leakage Omega, 2 values (>= 0)',
    'eps_alpha': 'robust-term boundary layer, 2 values (> 0)',
    'alpha_m0': 'design constant alpha_M^0 of the robust adaptive law, 2 values',
    'alpha_m_initial': 'initial robust-term estimate, 2 values',
    'k_1': 'backstepping gain k_1 of eq. (61) (> 0)',
    'k_2': 'backstepping gain k_2 of eq. (60) (> 0)',
    'input_map': 'coordinates of eq. (60): wheel | generalized',
    'nn_sign': 'sign of the NN term of eq. (60): +1 | -1',
}
for _law in ('proposed', 'comparison'):
    for _key, _text in _LAW.items():
        DESCRIPTIONS[f'{_law}.{_key}'] = f'{_law} law: {_text}'


@functools.lru_cache(maxsize=1)
def shipped_defaults():
    """Shared (``/**``) parameters of the default variant: paper + corrections + tuned."""
    files = variant_files('default')
    return dict(load_parameter_files(files).get(WILDCARD, {}))


def shipped_keys(*prefixes):
    """Shipped parameter names starting with one of ``prefixes`` (or equal to one)."""
    return [k for k in shipped_defaults()
            if any(k == p or k.startswith(p + '.') for p in prefixes)]


def shipped_specs(*prefixes, read_only=False):
    """:class:`Spec` for every shipped key under ``prefixes``."""
    specs = {}
    for key in shipped_keys(*prefixes):
        value = shipped_defaults()[key]
        rng = None
        if isinstance(value, float):
            rng = SIGNS if key.endswith('nn_sign') else POSITIVE
        specs[key] = Spec(DESCRIPTIONS[key], bounds=rng, read_only=read_only)
    return specs


def _infer_type(value):
    if isinstance(value, bool):
        return T.BOOL
    if isinstance(value, int):
        return T.INTEGER
    if isinstance(value, float):
        return T.DOUBLE
    if isinstance(value, str):
        return T.STRING
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, str) for v in value) and value:
            return T.STRING_ARRAY
        if all(isinstance(v, bool) for v in value) and value:
            return T.BOOL_ARRAY
        if all(isinstance(v, int) and not isinstance(v, bool) for v in value) and value:
            return T.INTEGER_ARRAY
        return T.DOUBLE_ARRAY
    raise TypeError(f'cannot infer a parameter type from {value!r}')


def _plain(value):
    """Parameter value as plain Python (arrays as lists)."""
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    return list(value)


def descriptor(name, spec, ptype):
    """Build the ``ParameterDescriptor`` of one parameter."""
    desc = ParameterDescriptor(name=name, type=ptype.value, description=spec.description,
                               read_only=spec.read_only,
                               additional_constraints=spec.constraints)
    if spec.bounds is not None and ptype == T.DOUBLE:
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(spec.bounds[0]), to_value=float(spec.bounds[1]), step=0.0)]
    elif spec.bounds is not None and ptype == T.INTEGER:
        desc.integer_range = [IntegerRange(from_value=int(spec.bounds[0]),
                                           to_value=int(spec.bounds[1]), step=0)]
    return desc


class ParameterSet:
    """Declares a node's parameters and keeps their values as a dotted dict."""

    def __init__(self, node, specs):
        self.node = node
        self.specs = dict(specs)
        self.view = {}
        self.declare(self.specs)

    def declare(self, specs):
        """
        Declare ``specs`` (name -> :class:`Spec`) and read their values.

        Raises ``KeyError`` naming a required parameter that is not set.
        """
        self.specs.update(specs)
        for name, spec in specs.items():
            default = spec.default if spec.default is not None \
                else shipped_defaults().get(name)
            ptype = spec.ptype if spec.ptype is not None else _infer_type(default)
            desc = descriptor(name, spec, ptype)
            # an empty array default cannot carry its type: declared by type, [] if unset
            empty = isinstance(default, (list, tuple)) and not default
            if spec.required or default is None or empty:
                self.node.declare_parameter(name, ptype, desc)
            else:
                self.node.declare_parameter(name, default, desc)
            try:
                value = self.node.get_parameter(name).value
            except ParameterUninitializedException:
                if not empty or spec.required:
                    raise KeyError(f'missing parameter {name!r} ({spec.description})') \
                        from None
                value = []
            self.view[name] = _plain(value)
        return self.view

    def candidate(self, parameters):
        """Return the view as it would be after setting ``parameters`` (rclpy Parameters)."""
        view = dict(self.view)
        view.update({p.name: _plain(p.value) for p in parameters})
        return view

    def update(self, parameters):
        """Record values that were set."""
        self.view.update({p.name: _plain(p.value) for p in parameters})
