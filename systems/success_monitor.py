"""``SuccessMonitor``: how high each object has risen, and whether the lift succeeded.

Records each object's height at initialization (its start) and outputs ``lift_heights``
(current minus start height per object [m]) and ``success`` (1.0 when every object is at least
``threshold`` above its start, the paper's 10 cm; else 0.0). Both read the station's
``body_poses`` output.
"""

import numpy as np
from pydrake.all import (
    AbstractValue,
    BasicVector,
    Context,
    DiscreteValues,
    EventStatus,
    LeafSystem,
    RigidBody,
    RigidTransform,
)

SUCCESS_HEIGHT = 0.10


class SuccessMonitor(LeafSystem):
    """Lift heights and success of a set of object bodies.

    Args:
        bodies: the object bodies to watch.
        threshold: the height each must rise for success [m].
    """

    def __init__(self, bodies: list[RigidBody], *, threshold: float = SUCCESS_HEIGHT):
        super().__init__()
        self._indices = [int(b.index()) for b in bodies]
        self._threshold = threshold
        self._poses = self.DeclareAbstractInputPort("body_poses",
                                                    AbstractValue.Make([RigidTransform()]))
        self._start = self.DeclareDiscreteState(len(bodies))
        self.DeclareInitializationDiscreteUpdateEvent(self._RecordStart)
        self.DeclareVectorOutputPort("lift_heights", len(bodies), self._CalcHeights)
        self.DeclareVectorOutputPort("success", 1, self._CalcSuccess)

    def threshold(self) -> float:
        """The success height [m]."""
        return self._threshold

    def _Heights(self, context: Context) -> np.ndarray:
        poses = self._poses.Eval(context)
        return np.array([poses[i].translation()[2] for i in self._indices])

    def _RecordStart(self, context: Context, state: DiscreteValues) -> EventStatus:
        state.set_value(self._start, self._Heights(context))
        return EventStatus.Succeeded()

    def _CalcHeights(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._Heights(context) - context.get_discrete_state(self._start).value())

    def _CalcSuccess(self, context: Context, output: BasicVector) -> None:
        heights = self._Heights(context) - context.get_discrete_state(self._start).value()
        output.SetFromVector([float(len(heights) > 0 and heights.min() >= self._threshold)])
