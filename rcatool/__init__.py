"""rcatool: root-cause analysis of control-valve faults from plant temperature logs.

Method: Zhang, Li, Cabassud & Dahhou (2017), "Root cause analysis of actuator
fault based on invertibility of interconnected system", IJMIC 27(4).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
