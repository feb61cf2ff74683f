"""The one adapter that turns a torch function into a Drake cost or constraint evaluator.

Drake calls a Python cost or constraint with either a float vector or a vector of
``AutoDiffXd`` (when a solver asks for gradients). ``TorchFunction`` handles both:

- float: the torch function is evaluated on the values (float64) and returned as numpy;
- ``AutoDiffXd``: torch is evaluated on the values, ``torch.autograd`` gives the Jacobian
  ``J = df/dx`` with respect to the function's inputs, and the result is ``AutoDiffXd`` with
  value ``f(x)`` and derivatives ``J @ dx/dz``, where ``dx/dz`` are the inputs' own
  derivatives with respect to the decision variables. Whatever maps the decision variables
  to the inputs (here, Drake kinematics) composes by the chain rule, so a torch energy is
  written once and used by both synthesis and the Drake program.

``tests/test_program.py`` checks the gradients against finite differences.
"""

from collections.abc import Callable

import numpy as np
import torch
from pydrake.all import ExtractGradient, ExtractValue, InitializeAutoDiff


class TorchFunction:
    """A torch function of one vector, callable with float or ``AutoDiffXd`` numpy vectors.

    Args:
        function: maps an (n,) float64 tensor to an (m,) tensor (or a scalar, m = 1). Its
            Jacobian takes one backward pass per output.
    """

    def __init__(self, function: Callable[[torch.Tensor], torch.Tensor]):
        self.function = function

    def Value(self, x: np.ndarray) -> np.ndarray:
        """(m,) f(x) for a float vector."""
        with torch.no_grad():
            y = self.function(torch.as_tensor(np.asarray(x, dtype=np.float64).reshape(-1)))
        return y.detach().numpy().reshape(-1)

    def ValueAndJacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(m,) f(x) and its (m, n) Jacobian with respect to x."""
        xt = torch.tensor(np.asarray(x, dtype=np.float64).reshape(-1), requires_grad=True)
        y = self.function(xt).reshape(-1)
        n, m = xt.numel(), y.numel()
        J = np.zeros((m, n))
        for i in range(m):
            (g,) = torch.autograd.grad(y[i], xt, retain_graph=i + 1 < m, allow_unused=True)
            if g is not None:
                J[i] = g.detach().numpy()
        return y.detach().numpy(), J

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """f(x) as an (m,) float array, or as ``AutoDiffXd`` when x is ``AutoDiffXd``."""
        return EvaluateWithJacobian(x, value=self.Value, value_and_jacobian=self.ValueAndJacobian)


def IsAutoDiff(x: np.ndarray) -> bool:
    """Whether a numpy vector holds ``AutoDiffXd`` (Drake asks for gradients)."""
    return np.asarray(x).dtype == object


def EvaluateWithJacobian(x: np.ndarray, *, value: Callable[[np.ndarray], np.ndarray],
                         value_and_jacobian: Callable[[np.ndarray], tuple[np.ndarray,
                                                                          np.ndarray]]
                         ) -> np.ndarray:
    """Evaluates a vector function for Drake, float or ``AutoDiffXd``, by the chain rule.

    Args:
        x: (n,) floats or ``AutoDiffXd``.
        value: x (floats) -> (m,) f(x).
        value_and_jacobian: x (floats) -> ((m,) f(x), (m, n) df/dx).

    Returns:
        (m,) floats, or ``AutoDiffXd`` with derivatives ``df/dx @ dx/dz`` when x carries
        derivatives with respect to decision variables z.
    """
    x = np.asarray(x).reshape(-1)
    if not IsAutoDiff(x):
        return np.asarray(value(x.astype(float)), float).reshape(-1)
    y, J = value_and_jacobian(ExtractValue(x).reshape(-1))
    return InitializeAutoDiff(np.asarray(y, float).reshape(-1), J @ ExtractGradient(x)).reshape(-1)


__all__ = ["EvaluateWithJacobian", "IsAutoDiff", "TorchFunction"]
