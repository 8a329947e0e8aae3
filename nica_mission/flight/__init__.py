"""How a vehicle flies a mission, and the one gate on it.

* :mod:`.legs`: how one leg is flown (straight or terrain-following) and its exact clearance over the
  conservative terrain;
* :mod:`.model`: items + home + terrain -> the flown path (:func:`fly`), per autopilot;
* :mod:`.checks`: :class:`Limits`, :func:`validate` -> :class:`ValidationReport`, the one tolerance policy.
"""

from .checks import TOLERANCE, Limits, ValidationReport, Violation, validate
from .legs import LegFigures, Legs, evaluate
from .model import FlownPath, FlownPoint, fly

__all__ = ["TOLERANCE", "Limits", "ValidationReport", "Violation", "validate", "LegFigures", "Legs", "evaluate",
           "FlownPath", "FlownPoint", "fly"]
