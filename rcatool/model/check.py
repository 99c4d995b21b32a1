"""Invertibility and distinguishability analysis of a plant (``rcatool plant check``).

Implements the checks of Zhang et al. (2017), §3 for this plant: relative
degrees and decoupling matrix of the process subsystem (eq. 11), left
invertibility of both subsystems (Theorem 1: differential output rank equal to
the number of inputs), the time scales, and — beyond the paper — which fault
causes leave distinguishable signatures in the flow under constant and moving
commands (model notes §3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from rcatool.model.actuator import simulate_valve, steady_travel, valve_poles
from rcatool.model.faults import CAUSE_IDS, CAUSES
from rcatool.model.plant import Plant
from rcatool.model.process import decoupling_matrix, process_jacobian, steady_state
from rcatool.model.simulate import make_command

__all__ = ["PlantCheck", "check_plant", "format_check", "fault_signatures", "DISTINGUISH_LIMIT"]

#: A pair of causes counts as distinguishable when the best fit of one cause's
#: flow signature by the other leaves more than this fraction of it unexplained.
DISTINGUISH_LIMIT = 0.05

#: Signature sample period [s] and the start-up transient [s] after onset.
_SIG_DT = 0.01
_TRANSIENT_S = 2.0

#: Relative parameter perturbation used for the (linearised) fault signatures.
_REL_STEP = 1e-3


@dataclass(frozen=True)
class PlantCheck:
    """Result of :func:`check_plant` (plain data; :meth:`to_dict` for output)."""

    operating_point: dict
    relative_degrees: tuple[int, int]
    decoupling_matrix: list[list[float]]
    decoupling_condition: float
    decoupling_condition_scaled: float
    process_left_invertible: bool
    actuator_left_invertible: dict
    valve_poles: dict
    process_poles: list[float]
    distinguishability: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def fault_signatures(plant: Plant, valve_name: str, excitation: str, *, duration: float = 40.0,
                     dt: float = _SIG_DT, amp: float = 0.1, period: float = 5.0,
                     seed: int = 0) -> dict[str, np.ndarray]:
    """Linearised flow change [m^3/s per unit relative parameter change] per cause.

    For each cause, the valve is simulated (exact ZOH) from its nominal steady
    state with the parameter raised by ``_REL_STEP`` times its nominal value from
    t = 0 on, under a command ``excitation`` (``constant`` or a moving one), and
    the flow difference to the nominal run is divided by ``_REL_STEP``.
    """
    valve = plant.valve(valve_name)
    n = int(round(duration / dt)) + 1
    rng = np.random.default_rng(seed)
    # the command the actuator acts on: the logged one plus the valve's offset
    pc = make_command(excitation, valve.pc_nominal, amp, period, n, dt, rng,
                      phase=period / 2) + valve.pc_offset
    x0 = (float(steady_travel(pc[0], valve)), 0.0)
    _, F0 = simulate_valve(pc, dt, valve, x0=x0)
    nominal = {"mu": valve.mu, "dP": valve.dP, "pc": valve.pc_nominal, "k": valve.k}
    kwarg = {"mu": "dmu", "dP": "ddP", "pc": "dpc", "k": "dk"}
    sigs = {}
    for cid in CAUSE_IDS:
        par = CAUSES[cid].parameter
        _, F = simulate_valve(pc, dt, valve, x0=x0, **{kwarg[par]: _REL_STEP * nominal[par]})
        sigs[cid] = (F - F0) / _REL_STEP
    return sigs


def _unexplained(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of signature a left after the least-squares fit c*b (0 = identical shape)."""
    na = float(np.linalg.norm(a))
    nb = float(np.linalg.norm(b))
    if na == 0:
        return 0.0
    if nb == 0:
        return 1.0
    c = float(a @ b) / (nb * nb)
    return float(np.linalg.norm(a - c * b)) / na


def _distinguishability(plant: Plant, valve_name: str, excitation: str) -> dict:
    sigs = fault_signatures(plant, valve_name, excitation)
    tail = slice(int(_TRANSIENT_S / _SIG_DT), None)
    scale = max(float(np.linalg.norm(s)) for s in sigs.values())
    visible = {c: float(np.linalg.norm(s)) > 1e-6 * scale for c, s in sigs.items()}
    pairs = []
    for c1, c2 in combinations(CAUSE_IDS, 2):
        if not (visible[c1] and visible[c2]):
            pairs.append({"causes": [c1, c2], "unexplained": None, "distinguishable": False,
                          "why": "at least one cause has no effect on the flow"})
            continue
        u = min(_unexplained(sigs[c1], sigs[c2]), _unexplained(sigs[c2], sigs[c1]))
        late = min(_unexplained(sigs[c1][tail], sigs[c2][tail]),
                   _unexplained(sigs[c2][tail], sigs[c1][tail]))
        pairs.append({"causes": [c1, c2], "unexplained": u,
                      "distinguishable": bool(u > DISTINGUISH_LIMIT),
                      "transient_only": bool(late < 1e-3)})
    return {"visible": visible, "pairs": pairs}


def check_plant(plant: Plant) -> PlantCheck:
    """Invertibility analysis of §3 at the plant's nominal operating point.

    * relative degrees r1 = r2 = 1: ``L_g h_i != 0`` for eq. 11 (dTp/dt depends
      on Fp directly);
    * decoupling matrix ``D = diag((Tpi-Tp)/Vp, (Tui-Tu)/Vu)`` [K/m^3] and its
      2-norm condition number, raw and with the inputs scaled by their nominal
      flows (the meaningful one: relative flow errors);
    * the process is left-invertible iff D is non-singular (differential output
      rank 2 = number of inputs, Theorem 1);
    * each valve (single input pc, single output F) is left-invertible: its
      transfer function ``Cv sqrt(dP/sg) Aa / (m s^2 + mu s + k)`` is not
      identically zero (relative degree 2);
    * valve and process poles [1/s];
    * fault-cause distinguishability per valve under constant and PRBS (+-10 %)
      commands (:func:`fault_signatures`).
    """
    proc = plant.process
    vp, vu = plant.valves
    Fp, Fu = vp.flow_nominal, vu.flow_nominal
    Tp, Tu = steady_state(Fp, Fu, proc)
    D = decoupling_matrix(Tp, Tu, proc)
    cond = float(np.linalg.cond(D))
    Ds = D @ np.diag([Fp, Fu])
    cond_s = float(np.linalg.cond(Ds))
    invertible = bool(abs(np.linalg.det(D)) > 0 and np.isfinite(cond))
    act = {}
    vpoles = {}
    for v in plant.valves:
        act[v.name] = bool(v.flow_gain * v.Aa != 0)
        vpoles[v.name] = [float(p.real) for p in valve_poles(v)]
    ppoles = sorted(float(e.real) for e in np.linalg.eigvals(process_jacobian(Tp, Tu, Fp, Fu, proc)))
    dist = {v.name: {ex: _distinguishability(plant, v.name, ex) for ex in ("constant", "prbs")}
            for v in plant.valves}
    return PlantCheck(
        operating_point={"Tp_degC": Tp, "Tu_degC": Tu, "Fp_m3_s": Fp, "Fu_m3_s": Fu,
                         "X1": vp.travel_nominal, "X2": vu.travel_nominal},
        relative_degrees=(1, 1), decoupling_matrix=D.tolist(), decoupling_condition=cond,
        decoupling_condition_scaled=cond_s, process_left_invertible=invertible,
        actuator_left_invertible=act, valve_poles=vpoles, process_poles=ppoles,
        distinguishability=dist)


def format_check(chk: PlantCheck) -> str:
    """Human-readable report of :func:`check_plant`."""
    op = chk.operating_point
    D = chk.decoupling_matrix
    lines = [
        "Invertibility analysis (Zhang et al. 2017, §3) at the nominal operating point",
        f"  operating point: Tp = {op['Tp_degC']:.5f} degC, Tu = {op['Tu_degC']:.5f} degC, "
        f"Fp = {op['Fp_m3_s']:.4g} m^3/s, Fu = {op['Fu_m3_s']:.4g} m^3/s",
        f"  relative degrees: r1 = {chk.relative_degrees[0]}, r2 = {chk.relative_degrees[1]}",
        f"  decoupling matrix D = diag((Tpi-Tp)/Vp, (Tui-Tu)/Vu) = "
        f"diag({D[0][0]:.5g}, {D[1][1]:.5g}) [K/m^3]",
        f"  condition number of D: {chk.decoupling_condition:.4g} "
        f"(with flows scaled by their nominal values: {chk.decoupling_condition_scaled:.4g})",
        f"  process subsystem left-invertible: {'yes' if chk.process_left_invertible else 'NO'} "
        "(D non-singular: differential output rank 2 = 2 inputs)",
    ]
    for name, ok in chk.actuator_left_invertible.items():
        lines.append(f"  {name} valve left-invertible: {'yes' if ok else 'NO'} "
                     "(SISO, relative degree 2, non-zero gain)")
    lines.append("  the cascade valve -> process is left-invertible: "
                 + ("yes" if chk.process_left_invertible and all(chk.actuator_left_invertible.values())
                    else "NO"))
    lines.append("Time scales")
    for name, poles in chk.valve_poles.items():
        tc = ", ".join(f"{p:.4g}" for p in poles)
        lines.append(f"  {name} valve poles: {tc} 1/s (time constants "
                     + ", ".join(f"{-1 / p:.3g} s" for p in poles) + ")")
    lines.append("  process poles: " + ", ".join(f"{p:.4g}" for p in chk.process_poles)
                 + " 1/s (time constants " + ", ".join(f"{-1 / p:.3g} s" for p in chk.process_poles) + ")")
    lines.append(f"Fault-cause distinguishability (linearised flow signatures over 40 s; a pair "
                 f"is distinguishable when > {DISTINGUISH_LIMIT:.0%} of one is unexplained by the "
                 "best-scaled other)")
    for vname, by_ex in chk.distinguishability.items():
        for ex, res in by_ex.items():
            label = "constant command" if ex == "constant" else "moving command (PRBS +-10 %)"
            lines.append(f"  {vname} valve, {label}:")
            for cid, vis in res["visible"].items():
                if not vis:
                    lines.append(f"    {cid}: no effect on the flow (not detectable)")
            for p in res["pairs"]:
                if p["unexplained"] is None:
                    continue
                verdict = "distinguishable" if p["distinguishable"] else "NOT distinguishable"
                if p["unexplained"] < 1e-3:
                    verdict += ": identical to first order"
                elif p["transient_only"]:
                    verdict += " only through the first ~1 s transient after onset (noise can hide it)"
                lines.append(f"    {p['causes'][0]} vs {p['causes'][1]}: {verdict} "
                             f"({p['unexplained']:.1%} unexplained)")
    return "\n".join(lines)
