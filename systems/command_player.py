"""``CommandPlayer``: plays recorded station commands open-loop, in a controller's place.

A replay (``mgdrake.pipeline.replay``) drives the station with the commands an exported
trajectory holds instead of a controller's. The player issues them the way the controller
did: a periodic discrete update at the control rate (each update holds the latest recorded
command at or before its time), outputs read from the discrete state, so the station sees
the same command at every step as in the recorded run.

Ports: outputs ``hand.desired_state`` (20 hand actuators, [q_d, v_d]),
``arm.desired_state`` (the UR10e's six joints, [q_d, v_d]) and ``action`` (the hand's
actuated finger targets then the arm's), as ``systems.lift_controller.LiftController``'s.
"""

import numpy as np
from pydrake.all import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

# A recorded time and an update time that differ by rounding are the same instant.
TIME_TOLERANCE_S = 1e-9


class CommandPlayer(LeafSystem):
    """Holds recorded commands, one control period at a time.

    Args:
        times_s: (N,) the commands' times [s], increasing.
        arm: (N, 12) the arm's [q_d, v_d] at those times.
        hand: (N, 40) the hand's [q_d, v_d].
        finger_rows: the hand actuators that are finger joints (for ``action``).
        period_s: the control period [s].
        start_s: when the played commands take over from the reach [s].
        end_s: when the episode ends [s].
    """

    def __init__(self, *, times_s: np.ndarray, arm: np.ndarray, hand: np.ndarray,
                 finger_rows: list[int], period_s: float, start_s: float, end_s: float):
        super().__init__()
        self._times = np.asarray(times_s, dtype=float)
        self._rows = np.concatenate([np.asarray(hand, float), np.asarray(arm, float)], axis=1)
        self._num_hand, self._num_arm = hand.shape[1], arm.shape[1]
        self._fingers = np.asarray(finger_rows, dtype=int)
        self.duration_s = float(end_s - start_s)
        self._command = self.DeclareDiscreteState(self._rows[0])
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._Update)
        self.DeclareVectorOutputPort("hand.desired_state", self._num_hand, self._CalcHand,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("arm.desired_state", self._num_arm, self._CalcArm,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("action", len(self._fingers) + self._num_arm // 2,
                                     self._CalcAction, prerequisites_of_calc={self.xd_ticket()})

    def CommandAt(self, t: float) -> np.ndarray:
        """The latest recorded [hand; arm] command at or before ``t`` (the first before it)."""
        k = np.searchsorted(self._times, t + TIME_TOLERANCE_S, side="right") - 1
        return self._rows[max(int(k), 0)]

    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        discrete_state.set_value(self.CommandAt(context.get_time()))
        return EventStatus.Succeeded()

    def _Value(self, context: Context) -> np.ndarray:
        return context.get_discrete_state(self._command).get_value()

    def _CalcHand(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._Value(context)[:self._num_hand])

    def _CalcArm(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._Value(context)[self._num_hand:])

    def _CalcAction(self, context: Context, output: BasicVector) -> None:
        value = self._Value(context)
        arm_q = value[self._num_hand:self._num_hand + self._num_arm // 2]
        output.SetFromVector(np.concatenate([value[self._fingers], arm_q]))
