"""One row of a node's parameter table (docs/CONTRACT.md, Parameters).

Every node declares its parameters from tables of :class:`ParameterSpec` with the one
function :func:`haptic_settle.nodes.common.declare_parameters`; the rclpy-free layers
(the plant, the driver, the guard, the experiment) keep their tables next to the code
that reads the values.
"""

from dataclasses import dataclass

__all__ = ['ParameterSpec']


@dataclass(frozen=True)
class ParameterSpec:
    """One ROS parameter: name, default, description and range.

    The default's type is the parameter's (a non-empty list makes an array parameter of
    its first item's type).  ``low``/``high`` make the descriptor's range (a
    FloatingPointRange or IntegerRange); a string names a parameter declared before it
    whose value is the bound.  ``unit`` is appended to the description; ``model`` tags
    the plant parameters with the plant model they belong to (``any``: all).
    """

    name: str
    default: object
    description: str
    low: float | str | None = None
    high: float | str | None = None
    unit: str = ''
    model: str = ''

    @property
    def text(self) -> str:
        """The descriptor's description: the description and the unit."""
        return f'{self.description}, {self.unit}' if self.unit else self.description
