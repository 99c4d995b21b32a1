"""Inherent flow characteristic of a control valve: flow from stem travel (model notes §7).

With the full travel ``X_full = Aa pc_max / k`` (nominal k; the travel fraction is 0.5 at
the nominal command when pc_max = 2 pc_nominal, as on the pilot) and the travel
fraction ``x = clip(X / X_full, 0, 1)``::

    F = Cv sqrt(dP / sg) X_full f(x)
    linear: f = x      equal_percentage: f = R^(x - 1)      quick_opening: f = sqrt(x)

(ISA-75.11.01 / IEC 60534-2-4 inherent characteristics; ``R`` the rangeability.)
``Cv sqrt(dP/sg) X_full`` is the full-open flow of every characteristic (f(1) = 1), so
``Cv`` [m^3/(s Pa^0.5) per unit travel] is the coefficient of the *linear* valve with
the same full-open flow; only for the linear valve is ``Cv sqrt(dP/sg)`` the flow per
unit travel at every travel. The paper's valve (eq. 12) is the linear one.

:func:`flow_travel` is the inverse (the travel that passes a flow), which the diagnosis
uses to start its valve state from a reconstructed flow.

Scalar, numba-callable kernels; :mod:`rcatool.model.actuator` re-exports them and adds
the array forms for a :class:`~rcatool.model.plant.ValveParams`. This module imports
nothing of the plant, so that :mod:`rcatool.model.plant` can use it.
"""

from __future__ import annotations

import math

from rcatool.jit import njit

__all__ = ["CHAR_LINEAR", "CHAR_EQUAL_PERCENTAGE", "CHAR_QUICK_OPENING", "travel_flow",
           "travel_flow_slope", "flow_travel"]

#: Kernel codes of the characteristics, in :data:`rcatool.model.plant.CHARACTERISTICS` order.
CHAR_LINEAR, CHAR_EQUAL_PERCENTAGE, CHAR_QUICK_OPENING = 0, 1, 2


@njit(cache=True, inline="always")
def travel_flow(X, g, X_full, code, R):
    """Flow [m^3/s] through a valve at stem travel ``X`` [model units] (model notes §7).

    ``F = g X_full f(x)``, ``x = clip(X / X_full, 0, 1)``, with ``g = Cv sqrt(dP/sg)``
    [m^3/s per unit travel] (the pressure-drop fault included), ``X_full = Aa pc_max / k``
    [model units] and ``f`` the inherent characteristic of ``code``:

    * 0 linear: ``F = g X`` exactly (the paper's eq. 12, no clip: the stem model has no
      end stops either, and every existing model and diagnosis kernel computes it so);
    * 1 equal percentage: ``f = R^(x - 1)`` (``R`` the rangeability [-]; f(0) = 1/R, the
      theoretical characteristic, which a real valve departs from near shut-off);
    * 2 quick opening: ``f = sqrt(x)``.

    Numba-callable scalar form; :func:`rcatool.model.actuator.valve_flow` is the array
    form for a :class:`~rcatool.model.plant.ValveParams`.
    """
    if code == 0:
        return g * X
    x = X / X_full
    if x < 0.0:
        x = 0.0
    elif x > 1.0:
        x = 1.0
    if code == 1:
        return g * X_full * R ** (x - 1.0)
    return g * X_full * math.sqrt(x)


@njit(cache=True, inline="always")
def travel_flow_slope(X, g, X_full, code, R):
    """Local flow gain ``dF/dX`` [m^3/s per unit travel] of :func:`travel_flow` at ``X``.

    linear ``g``; equal percentage ``g ln(R) R^(x - 1)``; quick opening
    ``g / (2 sqrt(x))`` (inf at x = 0); 0 outside ``[0, X_full]`` for the nonlinear
    characteristics (the clipped travel fraction does not move there).
    """
    if code == 0:
        return g
    x = X / X_full
    if x < 0.0 or x > 1.0:
        return 0.0
    if code == 1:
        return g * math.log(R) * R ** (x - 1.0)
    if x == 0.0:
        return math.inf
    return 0.5 * g / math.sqrt(x)


@njit(cache=True, inline="always")
def flow_travel(F, g, X_full, code, R):
    """Stem travel [model units] at which :func:`travel_flow` passes the flow ``F`` [m^3/s]
    (its inverse; model notes §7), with ``phi = F / (g X_full)`` the fraction of the
    full-open flow:

    * 0 linear: ``X = F / g`` exactly (the paper's eq. 12 inverted; no clip, as
      :func:`travel_flow`);
    * 1 equal percentage: ``x = 1 + ln(phi) / ln(R)``;
    * 2 quick opening: ``x = phi^2``;

    ``X = X_full clip(x, 0, 1)`` for the nonlinear characteristics (a flow below
    ``g X_full / R`` (equal percentage) or 0 (quick opening) gives the closed travel 0,
    a flow above the full-open one the full travel). ``g = 0`` gives 0.
    """
    if g == 0.0:
        return 0.0
    if code == 0:
        return F / g
    phi = F / (g * X_full)
    if phi >= 1.0:
        return X_full
    if code == 1:
        if phi * R <= 1.0:
            return 0.0
        return X_full * (1.0 + math.log(phi) / math.log(R))
    if phi <= 0.0:
        return 0.0
    return X_full * phi * phi
