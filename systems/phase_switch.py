"""``PhaseSwitch``: forwards one vector input before a switch time and another after it.

``apps/plan_and_lift.py`` drives the arm and hand from the reach trajectory until the reach
is done and from the lifting controller afterwards, in one simulation. Drake's
``PortSwitch`` needs an abstract selector signal; a time threshold is all this needs.
"""

import numpy as np
from pydrake.all import BasicVector, Context, LeafSystem


class PhaseSwitch(LeafSystem):
    """Output = input ``before`` while t < ``switch_time``, then input ``after``.

    Args:
        size: the vectors' size.
        switch_time: when to switch [s].
    """

    def __init__(self, size: int, *, switch_time: float):
        super().__init__()
        self._switch_time = float(switch_time)
        self._before = self.DeclareVectorInputPort("before", size)
        self._after = self.DeclareVectorInputPort("after", size)
        self.DeclareVectorOutputPort("output", size, self._Calc)

    def switch_time(self) -> float:
        return self._switch_time

    def _Calc(self, context: Context, output: BasicVector) -> None:
        port = self._before if context.get_time() < self._switch_time else self._after
        output.SetFromVector(np.asarray(port.Eval(context)))
