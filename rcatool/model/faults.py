"""The fault catalog: the five root causes of a control-valve fault.

Each root cause is an additive change of one actuator parameter of the valve
model ``m X'' + mu X' + k X = Aa pc``, ``F = Cv sqrt(dP/sg) X`` (Zhang et al.
2017, §5.1.2, V = [k, mu, pc, dP]; model notes §3). Causes are named by the
parameter they change, not by the paper's f1..f4 labels, which its own text
mixes up.

Five causes: the paper's four (``mu``, ``dP``, ``pc``, ``k``) and ``stiction``, an
additive change of the dry (Coulomb) friction ``Fc`` [N] with the static friction
keeping its ratio to it (model notes §7). :data:`CAUSE_IDS` is the order every
consumer (the replays, fits, decision rule, simulator and scorecard) indexes their
kernels by: 0 mu, 1 dP, 2 pc, 3 k, 4 Fc.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rcatool.errors import ConfigError
from rcatool.model.friction import with_stiction

__all__ = ["Cause", "CAUSES", "CAUSE_IDS", "get_cause", "steady_flow_fraction", "change_bounds",
           "changed_valve"]


@dataclass(frozen=True)
class Cause:
    """One root cause of a valve fault.

    Attributes
    ----------
    id : str
        Identifier used in reports (``stem_friction``, ...).
    parameter : str
        The valve parameter it changes (``mu``, ``dP``, ``pc``, ``k``, ``Fc``).
    unit : str
        SI unit of that parameter and of the estimated change.
    paper_label : str
        The paper's label (f1..f4; ``-`` for stiction, which the paper does not have).
    title : str
        Short plain-language name.
    description : str
        What physically happens, in a maintenance technician's words.
    damadics : str
        Equivalent faults of the DAMADICS benchmark (Bartys et al. 2006).
    effect : str
        How it shows in the flow.
    action : str
        Recommended maintenance action.
    needs_moving_command : bool
        True when the fault is invisible while the command is constant.
    """

    id: str
    parameter: str
    unit: str
    paper_label: str
    title: str
    description: str
    damadics: str
    effect: str
    action: str
    needs_moving_command: bool = False


CAUSES: dict[str, Cause] = {c.id: c for c in (
    Cause(
        id="stem_friction", parameter="mu", unit="N s/m", paper_label="f1",
        title="stem friction (clogging / stiction)",
        description="The valve stem moves against more friction than normal: packing too "
                    "tight, deposits on the stem or bushing, a twisted rod.",
        damadics="f4 bushing friction, f8 twisted servomotor rod",
        effect="slower valve response to command changes; no effect while the command is "
               "constant",
        action="Stroke-test the valve; inspect and clean the stem and bushing, adjust or "
               "replace the packing.",
        needs_moving_command=True),
    Cause(
        id="pressure_drop", parameter="dP", unit="Pa", paper_label="f2",
        title="change of pressure drop across the valve",
        description="The pressure difference across the valve has changed: a pump, "
                    "upstream or downstream restriction, or a blocked strainer.",
        damadics="f17 unexpected pressure-drop change across the valve",
        effect="flow gain changes at once by sqrt(dP'/dP), with no valve dynamics",
        action="Check upstream and downstream pressures, the supply pump and strainers; "
               "the valve itself may be sound."),
    Cause(
        id="pneumatic_leak", parameter="pc", unit="Pa", paper_label="f3",
        title="pneumatic leak (bellow seal / diaphragm / supply)",
        description="The actuator does not receive the commanded air pressure: a leaking "
                    "bellow seal, perforated diaphragm, housing leak or supply-pressure drop.",
        damadics="f9 servomotor housing leak, f10 diaphragm perforation, "
                 "f16 positioner supply-pressure drop",
        effect="a constant offset of the effective command, seen through the valve's "
               "second-order dynamics",
        action="Leak-test the actuator housing and diaphragm, check the positioner air "
               "supply and its regulator."),
    Cause(
        id="spring_stiffness", parameter="k", unit="N/m", paper_label="f4",
        title="spring or diaphragm fault",
        description="The actuator spring (or diaphragm stiffness) has changed: a fatigued, "
                    "broken or wrongly fitted spring.",
        damadics="f11 servomotor spring fault",
        effect="changes both the gain (travel per unit pressure) and the speed of the valve",
        action="Bench-test the actuator spring range; replace the spring or diaphragm."),
    Cause(
        id="stiction", parameter="Fc", unit="N", paper_label="-",
        title="dry stem friction (stiction)",
        description="The stem sticks: dry (Coulomb and static) friction in the packing or "
                    "bushing swallows small command changes (a dead band of 2 Fc / k of travel) "
                    "and makes larger ones jump when the stem breaks away; under a controller it "
                    "causes a slow limit cycle (hunting).",
        damadics="f4 increased bushing friction (its dry part); not the paper's viscous f1",
        effect="command changes inside the dead band do not move the valve; a move beyond it "
               "jumps by about (Fs - Fc) / k (stick-slip); no effect while the command is constant",
        action="Stroke-test the valve (dead band and stick-slip in % of travel); check the "
               "packing and stem, lubricate or repack.",
        needs_moving_command=True),
)}

#: Cause ids in catalog order.
CAUSE_IDS: tuple[str, ...] = tuple(CAUSES)

#: Scale of a stiction change when the valve has little or no Coulomb friction [% of travel,
#: dead band]: the size finite-difference steps and relative changes are taken against
#: (Fc is 0 on a data sheet that does not state it, and a step of 0 is no step).
STICTION_SCALE_PERCENT = 1.0
#: Largest dead band a fitted stiction change may reach [% of travel]: beyond it the stem
#: barely follows any command, and the fit has nothing left to resolve.
STICTION_MAX_PERCENT = 40.0


def get_cause(cause_id: str) -> Cause:
    """The :class:`Cause` called ``cause_id``; ConfigError naming the allowed ids otherwise."""
    try:
        return CAUSES[cause_id]
    except KeyError:
        import difflib
        hint = difflib.get_close_matches(cause_id, list(CAUSES), n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise ConfigError(f"unknown cause {cause_id!r}{extra}; expected one of "
                          f"{', '.join(CAUSES)}") from None


def changed_valve(valve, cause_id: str, delta: float):
    """(valve, command offset [Pa]) after a change ``delta`` of cause ``cause_id`` (its SI
    unit): an additive change of its parameter (module doc); the leak is a command offset,
    not a valve parameter; a spring fault keeps the valve's full travel of the
    characteristic (``x_full``); stiction moves Fs with Fc
    (:func:`rcatool.model.friction.with_stiction`)."""
    if cause_id == "pneumatic_leak":
        return valve, float(delta)
    if cause_id == "stiction":
        return with_stiction(valve, delta), 0.0
    if cause_id == "spring_stiffness":
        return dataclasses.replace(valve, k=valve.k + delta, x_full=valve.travel_full), 0.0
    param = {"stem_friction": "mu", "pressure_drop": "dP"}[cause_id]
    return dataclasses.replace(valve, **{param: getattr(valve, param) + delta}), 0.0


def steady_flow_fraction(valve, cause_id: str, delta: float) -> float:
    """Relative change of the steady-state flow a cause's parameter change makes [-].

    At steady state the valve model ``m X'' + mu X' + k X = Aa pc`` gives
    ``X = Aa pc / k`` and ``F = Cv sqrt(dP/sg) X`` (model notes §1, §3), so at
    the nominal command ``pc0`` a change ``delta`` of

    * ``dP``: ``F'/F = sqrt(1 + delta/dP)``;
    * ``pc`` (a leak offsets the diaphragm pressure): ``F'/F = 1 + delta/pc0``;
    * ``k``: ``F'/F = k / (k + delta)``;
    * ``mu``: no steady-state effect (0);
    * ``Fc`` (stiction): none either (0): a dead band offsets the stem's rest position by
      up to ``Fc / k`` either way, by the direction of the last move, not on average.

    With a nonlinear characteristic (model notes §7) the leak and the spring move the
    travel, and the flow follows the characteristic: ``F'/F = f(x') / f(x)`` with the
    steady travels ``X = Aa (pc0 + pc_offset) / k`` before and ``Aa (pc0 + pc_offset +
    delta) / k`` (leak) or ``Aa (pc0 + pc_offset) / (k + delta)`` (spring) after
    (:func:`rcatool.model.actuator.valve_flow`); dP scales every characteristic's flow
    alike.

    Returns ``|F'/F - 1|`` (inf when the change drives the flow to a
    non-physical value). ``valve`` is a :class:`rcatool.model.plant.ValveParams`.
    """
    cause = get_cause(cause_id)
    if cause.parameter in ("mu", "Fc"):
        return 0.0
    if cause.parameter in ("pc", "k") and valve.characteristic != "linear":
        return _characteristic_flow_fraction(valve, cause.parameter, delta)
    if cause.parameter == "dP":
        r = 1.0 + delta / valve.dP
        return abs(r ** 0.5 - 1.0) if r >= 0 else float("inf")
    if cause.parameter == "pc":
        return abs(delta / valve.pc_nominal)
    r = valve.k + delta
    return abs(valve.k / r - 1.0) if r > 0 else float("inf")


def _characteristic_flow_fraction(valve, parameter: str, delta: float) -> float:
    """``|F'/F - 1|`` of a leak (``parameter`` "pc") or spring ("k") change ``delta`` through
    a nonlinear characteristic (:func:`steady_flow_fraction`)."""
    from rcatool.model.actuator import valve_flow  # numba kernels: loaded when needed
    u = valve.pc_nominal + valve.pc_offset
    if parameter == "pc":
        X1 = valve.Aa * (u + delta) / valve.k
    else:
        if valve.k + delta <= 0:
            return float("inf")
        X1 = valve.Aa * u / (valve.k + delta)
    F0 = float(valve_flow(valve.travel_nominal, valve))
    if F0 <= 0:
        return float("inf")
    return abs(float(valve_flow(X1, valve)) / F0 - 1.0)


def change_bounds(valve) -> dict[str, tuple[float, float, float]]:
    """Per cause: (lowest change, highest change, scale) of its parameter (SI units)
    for a :class:`rcatool.model.plant.ValveParams`.

    The scale is the parameter's nominal value; for stiction, whose nominal Fc is often 0,
    the larger of Fc and the Fc of a :data:`STICTION_SCALE_PERCENT` dead band. Bounds keep
    the adapted model physical: friction and stiffness stay positive, the pressure drop
    stays positive, the leak stays within the command range, the dead band below
    :data:`STICTION_MAX_PERCENT`.
    """
    from rcatool.model.friction import coulomb_from_dead_band  # numba kernels: when needed
    span = valve.pc_max - valve.pc_min
    Fc = valve.coulomb_friction
    return {
        "stem_friction": (-0.95 * valve.mu, 20.0 * valve.mu, valve.mu),
        "pressure_drop": (-0.99 * valve.dP, 10.0 * valve.dP, valve.dP),
        "pneumatic_leak": (-span, span, valve.pc_nominal),
        "spring_stiffness": (-0.9 * valve.k, 10.0 * valve.k, valve.k),
        "stiction": (-Fc, coulomb_from_dead_band(valve, STICTION_MAX_PERCENT) - Fc,
                     max(Fc, coulomb_from_dead_band(valve, STICTION_SCALE_PERCENT))),
    }


#: Finite-difference step of a change's signature, as a fraction of the parameter's scale.
SENSITIVITY_STEP_FRACTION = 1e-3


def sensitivity_step(valve, cause_id: str, scale: float | None = None) -> float:
    """The finite-difference step [SI unit of the cause's parameter] for the signature of a
    change (its residual's derivative with respect to the change).

    ``SENSITIVITY_STEP_FRACTION`` of the parameter's scale (:func:`change_bounds`), or, for
    the causes that act through the stem's force balance
    ``Aa (pc + pc_offset) = k X +- friction`` (model notes §7), the change that moves that
    force by ``Fc + Fs`` at the nominal operating point, whichever is larger: a leak
    ``(Fc + Fs) / Aa`` [Pa], a spring ``(Fc + Fs) / X`` [N/m] (X the nominal travel). A stem
    stops with a net force within the kinetic band (``|f| <= Fc``) and breaks away beyond
    ``Fs``; a smaller change leaves a stem stuck under a still command where it is, so the
    replay does not move and a smaller step measures no signature at all. ``scale``: the
    parameter's scale, when the caller has :func:`change_bounds` already.
    """
    if scale is None:
        scale = change_bounds(valve)[cause_id][2]
    step = SENSITIVITY_STEP_FRACTION * scale
    band = max(0.0, valve.coulomb_friction) + max(0.0, valve.static_friction)
    if band > 0.0:
        if cause_id == "pneumatic_leak":
            step = max(step, band / valve.Aa)
        elif cause_id == "spring_stiffness" and valve.travel_nominal > 0:
            step = max(step, band / valve.travel_nominal)
    return step
