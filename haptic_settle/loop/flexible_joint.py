"""The flexible mock joint: motor, elastic joint and link under an inner torque loop.

The plant of :class:`haptic_settle.theory.plants.FlexiblePlant` (link-side quantities)::

    I_m th_m'' = u - k_j (th_m - th_l) - d_j (th_m' - th_l') - b_m th_m'
    I_l th_l'' =     k_j (th_m - th_l) + d_j (th_m' - th_l') - b_l th_l'
    u = tau_d + K_T (tau_d - tau_j) - D_T tau_j',   tau_j = k_j (th_m - th_l)

stepped exactly: the wall's command ``tau_d`` is held over the period, the torque loop
runs ``N = torque_rate * period`` substeps per period, each computing ``u`` from the
state at its start and holding it over the substep, which the matrix exponential of
the open-loop motor/link dynamics advances exactly (no integrator).  The measured
position is the link's ``th_l``; with the realism options off the samples equal the
theory's (:func:`haptic_settle.theory.general.sampled_response`).

Realism on top (:class:`.mock_joint.Realism`): noise and quantization of the measured
position as for the rigid joint; the motor torque ``u`` saturates at
``torque_saturation``; Coulomb friction opposes the motor's motion, and a motor at rest
sticks (motor held, the link swinging on the joint spring) while the torque on it stays
below the breakaway torque ``max(static_friction, coulomb_friction)``; friction stops
the motor at a reversal within a substep, it cannot reverse it.  Pure Python, no rclpy.
"""

import math

from haptic_settle.theory.plant import zoh
from haptic_settle.theory.plants import FlexiblePlant, Plant, RigidPlant, substeps
import numpy as np

from .mock_joint import check_joint, MockJoint, Realism, SafetyLimits

__all__ = ['FlexibleMockJoint', 'make_joint']

_NO_LIMITS = SafetyLimits()
_IDEAL = Realism()


def _open_loop(plant: FlexiblePlant, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of the motor/link dynamics, state ``[th_m, th_l, th_m', th_l']``, input ``u``."""
    from scipy.linalg import expm  # here: see theory/stability.py, _crossings

    i_m, i_l = plant.motor_inertia, plant.link_inertia
    k, d = plant.joint_stiffness, plant.joint_damping
    b_m, b_l = plant.motor_damping, plant.link_damping
    augmented = np.zeros((5, 5))
    augmented[0, 2] = augmented[1, 3] = 1.0
    augmented[2, :4] = np.array([-k, k, -d - b_m, d]) / i_m
    augmented[3, :4] = np.array([k, -k, d, -d - b_l]) / i_l
    augmented[2, 4] = 1.0 / i_m
    exponential = expm(augmented * dt)
    return exponential[:4, :4], exponential[:4, 4]


class FlexibleMockJoint(MockJoint):
    """A flexible joint with the interface of :class:`.mock_joint.MockJoint`.

    ``position`` and ``velocity`` are the link's (rad, rad/s), ``motor_position`` and
    ``motor_velocity`` the motor's (link side).  Safety and brake as for the rigid
    joint; braked, both bodies hold still.

    :param plant: :class:`~haptic_settle.theory.plants.FlexiblePlant`.
    :param period: sampling period ``T`` in s; ``torque_rate * T`` must be an integer.
    :param initial_position: both bodies at rest there (the joint unloaded); also after
        :meth:`reset`.
    :raises ValueError: with the reason, on an unusable value.
    """

    def __init__(self, plant: FlexiblePlant, period: float = 1e-3,
                 initial_position: float = 0.0, limits: SafetyLimits = _NO_LIMITS,
                 realism: Realism = _IDEAL):
        reason = check_joint(plant.link_inertia, 0.0, 0.0, period, limits, realism)
        if reason:
            raise ValueError(reason)
        count = substeps(plant, period)
        super().__init__(plant.link_inertia, period=period, initial_position=initial_position,
                         limits=limits, realism=realism)
        self.plant = plant
        self._substeps = count
        h = period / count
        ad, bd = _open_loop(plant, h)
        # Python floats: x_next = Ad x + Bd u in scalar products (no array overhead).
        self._rows = tuple(zip(*ad.T.tolist(), bd.tolist(), strict=True))
        # Motor stuck: the link alone on the joint spring, driven by k_j th_m.
        stuck_phi, stuck_gamma = zoh(
            mass=plant.link_inertia, damping=plant.joint_damping + plant.link_damping,
            stiffness=plant.joint_stiffness, dt=h)
        self._stuck = tuple(zip(*stuck_phi.T.tolist(),
                                (stuck_gamma * plant.joint_stiffness).tolist(), strict=True))
        self.motor_position = self.initial_position
        self.motor_velocity = 0.0

    def brake(self, why: str) -> None:
        """Engage the brake: zero torque, both bodies hold still; keep the first reason."""
        super().brake(why)
        self.motor_velocity = 0.0

    def reset(self) -> None:
        """Release the brake and put both bodies at rest at ``initial_position``."""
        super().reset()
        self.motor_position = self.initial_position
        self.motor_velocity = 0.0

    def _motor_torque(self, torque: float, state: tuple[float, ...]) -> float:
        """Return the torque loop's ``u`` for the held command ``torque`` (Nm), saturated."""
        plant = self.plant
        joint_torque = plant.joint_stiffness * (state[0] - state[1])
        joint_rate = plant.joint_stiffness * (state[2] - state[3])
        u = torque + plant.torque_gain * (torque - joint_torque) \
            - plant.torque_damping * joint_rate
        saturation = self.realism.torque_saturation
        return min(max(u, -saturation), saturation)

    def _advance(self, u: float, state: tuple[float, ...]) -> list[float]:
        """Return the exact substep of the motor/link dynamics under the held torque ``u``."""
        th_m, th_l, w_m, w_l = state
        return [a * th_m + b * th_l + c * w_m + d * w_l + g * u
                for a, b, c, d, g in self._rows]

    def _substep(self, u: float, state: tuple[float, ...]) -> list[float]:
        """Advance one substep under the motor torque ``u`` with friction (if any)."""
        realism = self.realism
        friction = realism.coulomb_friction
        breakaway = max(friction, realism.static_friction)
        if not breakaway:
            return self._advance(u, state)
        plant = self.plant
        w_m = state[2]
        if w_m == 0.0:
            net = (u - plant.joint_stiffness * (state[0] - state[1])
                   + plant.joint_damping * state[3])
            if abs(net) <= breakaway:  # stuck: the link alone moves
                link = [a * state[1] + b * state[3] + g * state[0]
                        for a, b, g in self._stuck]
                return [state[0], link[0], 0.0, link[1]]
            u -= math.copysign(friction, net)
        else:
            u -= math.copysign(friction, w_m)
        after = self._advance(u, state)
        if w_m != 0.0 and (after[2] > 0.0) != (w_m > 0.0):
            after[2] = 0.0  # friction stops the motor; it cannot reverse it
        return after

    def step(self, torque: float) -> None:
        """Advance by one period under the held command ``torque`` (Nm, checked).

        Braked: nothing moves.  Afterwards the link's position and velocity limits are
        checked.
        """
        if self.braked:
            return
        state = (self.motor_position, self.position, self.motor_velocity, self.velocity)
        for _ in range(self._substeps):
            state = self._substep(self._motor_torque(torque, state), state)
        self.motor_position, self.position, self.motor_velocity, self.velocity = state
        self._check_limits()


def make_joint(plant: Plant, period: float = 1e-3, initial_position: float = 0.0,
               limits: SafetyLimits = _NO_LIMITS, realism: Realism = _IDEAL
               ) -> MockJoint:
    """Return the mock joint of ``plant``: the rigid ZOH joint or the flexible one."""
    if isinstance(plant, RigidPlant):
        return MockJoint(plant.inertia, plant.damping, plant.stiffness, period,
                         initial_position, limits, realism)
    return FlexibleMockJoint(plant, period, initial_position, limits, realism)
