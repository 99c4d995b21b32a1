"""Invertibility and distinguishability analysis of a plant (``rcatool plant check``).

Implements the checks of Zhang et al. (2017), §3 for this plant: relative
degrees and decoupling matrix of the process subsystem (eq. 11), left
invertibility of both subsystems (Theorem 1: differential output rank equal to
the number of inputs), the time scales, and — beyond the paper — which fault
causes leave distinguishable signatures in the flow under constant and moving
commands (model notes §3), and what each valve's characteristic and dry friction
do to that (model notes §7): the local gain of the characteristic at the operating
point (which the invertibility and the signatures are linearised with), and the dead
band, which swallows command moves smaller than it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from rcatool.model.actuator import (flow_gain, relative_gain, simulate_valve, steady_travel,
                                    valve_flow_slope, valve_poles)
from rcatool.model.faults import CAUSE_IDS, CAUSES, change_bounds
from rcatool.model.friction import (DEAD_BAND_HEALTHY_PERCENT, dead_band_percent,
                                    has_dry_friction, simulate_valve_friction,
                                    stick_slip_jump_percent)
from rcatool.model.plant import Plant, ValveParams
from rcatool.model.process import decoupling_matrix, process_jacobian, steady_state
from rcatool.model.simulate import make_command

__all__ = ["PlantCheck", "check_plant", "format_check", "fault_signatures", "DISTINGUISH_LIMIT",
           "actuator_analysis", "sampled_signature", "friction_lag_s", "lost_to_sampling"]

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
    actuators: dict = field(default_factory=dict)
    excitation_amp: float = 0.1
    warnings: list = field(default_factory=list)
    sample_period_s: float | None = None
    sampling: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def fault_signatures(plant: Plant, valve_name: str, excitation: str, *, duration: float = 40.0,
                     dt: float = _SIG_DT, amp: float = 0.1, period: float = 5.0,
                     seed: int = 0) -> dict[str, np.ndarray]:
    """Linearised flow change [m^3/s per unit relative parameter change] per cause.

    For each cause, the valve is simulated (exact ZOH) from its nominal steady
    state with the parameter raised by ``_REL_STEP`` times its nominal value from
    t = 0 on, under a command ``excitation`` (``constant`` or a moving one), and
    the flow difference to the nominal run is divided by ``_REL_STEP``. The flow goes
    through the valve's characteristic, so the signatures carry its local gain; the
    healthy dry friction is left out (a dead band has no linearisation: it swallows a
    small parameter change whole), and is analysed apart (:func:`actuator_analysis`).
    Stiction's signature is that of a Coulomb friction of ``_REL_STEP`` times its scale
    (:func:`rcatool.model.faults.change_bounds`: the Fc of a 1 % dead band) on the
    frictionless valve, both runs by the Karnopp integrator
    (:func:`rcatool.model.friction.simulate_valve_friction`): every move then stops short
    by ``Fc / k`` of travel, in the direction of the move.
    """
    valve = _without_dry_friction(plant.valve(valve_name))
    n = int(round(duration / dt)) + 1
    rng = np.random.default_rng(seed)
    # the command the actuator acts on: the logged one plus the valve's offset
    pc = make_command(excitation, valve.pc_nominal, amp, period, n, dt, rng,
                      phase=period / 2) + valve.pc_offset
    x0 = (float(steady_travel(pc[0], valve)), 0.0)
    _, F0 = simulate_valve(pc, dt, valve, x0=x0)
    scale = change_bounds(valve)   # per cause: (lo, hi, its nominal value or scale)
    kwarg = {"mu": "dmu", "dP": "ddP", "pc": "dpc", "k": "dk", "Fc": "dFc"}
    sigs = {}
    for cid in CAUSE_IDS:
        par = CAUSES[cid].parameter
        step = {kwarg[par]: _REL_STEP * scale[cid][2]}
        if par == "Fc":   # both runs by the Karnopp integrator, stuck at rest at the start
            start = np.array([x0[0], 0.0, 1.0])
            _, Fk0, _ = simulate_valve_friction(pc, dt, valve, state=start.copy(), substep_s=dt)
            _, F, _ = simulate_valve_friction(pc, dt, valve, state=start, substep_s=dt, **step)
            sigs[cid] = (F - Fk0) / _REL_STEP
        else:
            _, F = simulate_valve(pc, dt, valve, x0=x0, **step)
            sigs[cid] = (F - F0) / _REL_STEP
    return sigs


def sampled_signature(sig: np.ndarray, dt: float, period_s: float | None) -> np.ndarray:
    """A fine-grid signature ``sig`` (step ``dt`` [s]) as a log sampled every ``period_s``
    [s] sees it: its means over the sample periods ``[k T, (k + 1) T)`` (the fluid's heat
    balance integrates the flow over a period, ``T(t_k+1) - T(t_k) ~ int F dt``, so a
    change shorter than one period survives only as its share of the period's mean).
    ``None`` or a period at or below ``dt``: the signature itself."""
    if period_s is None or period_s <= dt * (1 + 1e-9):
        return sig
    m = max(1, int(round(period_s / dt)))
    n = sig.size // m
    return sig[:n * m].reshape(n, m).mean(axis=1)


def friction_lag_s(valve: ValveParams) -> float:
    """The mean delay [s] a doubling of the viscous friction mu adds to every move of the
    valve: the valve ``m X'' + mu X' + k X = Aa pc`` has the transfer function
    ``G(s) = Aa / (m s^2 + mu s + k)``, whose mean delay (first moment of its impulse
    response) is ``-G'(0) / G(0) = mu / k`` (model notes sec. 2); doubling mu adds ``mu / k``."""
    return valve.mu / valve.k


def _without_dry_friction(valve: ValveParams) -> ValveParams:
    if not has_dry_friction(valve):
        return valve
    return dataclasses.replace(valve, coulomb_friction=0.0, static_friction=0.0)


def actuator_analysis(valve: ValveParams, excitation_amp: float = 0.1) -> dict:
    """Characteristic and dry friction of one valve at its nominal operating point (§7).

    Returns a dict (SI units, % of the full travel ``X_full = Aa pc_max / k``):

    * ``characteristic``, ``rangeability`` [-];
    * ``travel_fraction`` x = X_nominal / X_full [-];
    * ``flow_slope_m3_s_per_travel``: the local gain dF/dX at the nominal travel
      (:func:`rcatool.model.actuator.valve_flow_slope`) and ``slope_vs_linear``, that
      gain over the linear valve's ``Cv sqrt(dP/sg)`` [-];
    * ``relative_gain``: ``(dF/F) / (dX/X) = x f'(x) / f(x)`` [-], 1 for a linear valve,
      ``0.5 ln R`` for an equal-percentage one at x = 0.5 (model notes §7): a model with
      the wrong characteristic misfits every move by this factor;
    * ``coulomb_friction_N``, ``static_friction_N``; ``dead_band_percent`` ``100 (2 Fc / k)
      / X_full``; ``stick_slip_jump_percent`` ``100 ((Fs - Fc) / k) / X_full``;
    * ``move_percent``: the travel a switch of the check's PRBS (command from
      ``(1 - amp)`` to ``(1 + amp)`` times nominal) asks for, ``100 * 2 amp pc_nominal /
      pc_max``; ``move_reaching_stem``: the fraction of it left after the dead band,
      ``max(0, 1 - dead band / move)`` (0: every move is swallowed);
    * ``warnings``: plain-language findings (moves swallowed or mostly swallowed, a dead
      band beyond :data:`DEAD_BAND_HEALTHY_PERCENT`, a travel at an end stop).
    """
    X0 = valve.travel_nominal
    x0 = X0 / valve.travel_full
    slope = float(valve_flow_slope(X0, valve))
    g = flow_gain(valve)
    db = dead_band_percent(valve)
    jump = stick_slip_jump_percent(valve)
    move = 100.0 * 2.0 * excitation_amp * valve.pc_nominal / valve.pc_max
    reach = max(0.0, 1.0 - db / move) if move > 0 else 0.0
    warnings = []
    name = valve.name
    if not (math.isfinite(slope) and slope != 0.0):
        warnings.append(f"{name} valve: at the nominal command its travel is at an end stop "
                        f"(x = {x0:.3g}): the flow does not respond to travel there (local gain "
                        f"{slope:.3g}), the valve is not invertible at this operating point")
    if db > 0 and move > 0:
        if db >= move:
            warnings.append(f"{name} valve: dead band {db:.3g} % of travel >= the {move:.3g} % "
                            f"move of a +-{excitation_amp:.0%} command: every such move is "
                            "swallowed (the stem does not move), so no cause shows under this "
                            "excitation; the moving-command analysis below assumes the stem "
                            "follows")
        elif db >= 0.5 * move:
            warnings.append(f"{name} valve: dead band {db:.3g} % of travel swallows "
                            f"{db / move:.0%} of each {move:.3g} % move of a "
                            f"+-{excitation_amp:.0%} command (the stem moves by the rest, "
                            f"with a stick-slip jump of {jump:.3g} %)")
    if db > DEAD_BAND_HEALTHY_PERCENT:
        warnings.append(f"{name} valve: dead band {db:.3g} % of travel exceeds the "
                        f"< {DEAD_BAND_HEALTHY_PERCENT:g} % of a healthy valve (stiction: under a "
                        "controller, expect a slow limit cycle)")
    return {"characteristic": valve.characteristic, "rangeability": valve.rangeability,
            "travel_fraction": x0, "flow_slope_m3_s_per_travel": slope,
            "slope_vs_linear": slope / g if g > 0 else float("nan"),
            "relative_gain": relative_gain(valve),
            "coulomb_friction_N": valve.coulomb_friction,
            "static_friction_N": valve.static_friction,
            "dead_band_percent": db, "stick_slip_jump_percent": jump,
            "move_percent": move, "move_reaching_stem": reach, "warnings": warnings}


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


def _distinguishability(plant: Plant, valve_name: str, excitation: str, amp: float,
                        period_s: float | None = None) -> dict:
    """Visibility and pairwise separation of the causes' flow signatures, as sampled every
    ``period_s`` [s] (:func:`sampled_signature`; None: the fine grid)."""
    sigs = {c: sampled_signature(s, _SIG_DT, period_s)
            for c, s in fault_signatures(plant, valve_name, excitation, amp=amp).items()}
    step = _SIG_DT if period_s is None else max(_SIG_DT, period_s)
    tail = slice(int(math.ceil(_TRANSIENT_S / step - 1e-9)), None)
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


def _lost(plant: Plant, valve_name: str, period_s: float, excitation_amp: float) -> list:
    """The cause pairs of one valve that its fine-grid signatures separate and the same
    signatures sampled every ``period_s`` [s] do not, per excitation (constant, PRBS)."""
    lost = []
    for ex in ("constant", "prbs"):
        fine = _distinguishability(plant, valve_name, ex, excitation_amp)
        coarse = _distinguishability(plant, valve_name, ex, excitation_amp, period_s)
        for pf, pc in zip(fine["pairs"], coarse["pairs"]):
            if pf["distinguishable"] and not pc["distinguishable"]:
                lost.append({"excitation": ex, "causes": pf["causes"],
                             "unexplained_fine": pf["unexplained"],
                             "unexplained_sampled": pc["unexplained"]})
    return lost


def lost_to_sampling(plant: Plant, valve_name: str, period_s: float,
                     excitation_amp: float = 0.1) -> dict[str, frozenset]:
    """The cause pairs a log sampled every ``period_s`` [s] cannot separate on valve
    ``valve_name`` although a fine grid could: ``{"constant": ..., "moving": ...}`` (the
    command constant, or moving as a PRBS of ``excitation_amp``), each a frozenset of
    frozenset pairs of cause names. What separated them is a transient shorter than the
    period (the valve's own dynamics, 0.25 s): the samples do not carry it."""
    out = {"constant": set(), "moving": set()}
    for lost in _lost(plant, valve_name, period_s, excitation_amp):
        key = "constant" if lost["excitation"] == "constant" else "moving"
        out[key].add(frozenset(lost["causes"]))
    return {k: frozenset(v) for k, v in out.items()}


def _sampling(plant: Plant, period_s: float, excitation_amp: float) -> dict:
    """What a log sampled every ``period_s`` [s] can still separate, per valve: the
    distinguishability of the signatures sampled at that period (:func:`sampled_signature`)
    under constant and PRBS commands, the separations the fine grid has and the sampled
    log loses, and the friction lag per move (:func:`friction_lag_s`) against the period."""
    out = {}
    for v in plant.valves:
        coarse = {ex: _distinguishability(plant, v.name, ex, excitation_amp, period_s)
                  for ex in ("constant", "prbs")}
        lost = _lost(plant, v.name, period_s, excitation_amp)
        lag = friction_lag_s(v)
        out[v.name] = {"distinguishability": coarse, "lost": lost,
                       "friction_lag_per_move_s": lag,
                       "friction_lag_samples": lag / period_s,
                       "friction_below_one_sample": bool(lag < period_s)}
    return out


def check_plant(plant: Plant, *, excitation_amp: float = 0.1,
                sample_period_s: float | None = None) -> PlantCheck:
    """Invertibility analysis of §3 at the plant's nominal operating point.

    * relative degrees r1 = r2 = 1: ``L_g h_i != 0`` for eq. 11 (dTp/dt depends
      on Fp directly);
    * decoupling matrix ``D = diag((Tpi-Tp)/Vp, (Tui-Tu)/Vu)`` [K/m^3] and its
      2-norm condition number, raw and with the inputs scaled by their nominal
      flows (the meaningful one: relative flow errors);
    * the process is left-invertible iff D is non-singular (differential output
      rank 2 = number of inputs, Theorem 1);
    * each valve (single input pc, single output F) is left-invertible: its
      linearised transfer function ``(dF/dX) Aa / (m s^2 + mu s + k)`` is not
      identically zero (relative degree 2), ``dF/dX`` the local gain of its
      characteristic at the nominal travel (``Cv sqrt(dP/sg)`` for a linear valve; 0 at
      an end stop of a nonlinear one);
    * valve and process poles [1/s];
    * fault-cause distinguishability per valve under constant and PRBS
      (+-``excitation_amp`` of the nominal command) commands (:func:`fault_signatures`);
    * per valve, the characteristic's local and relative gain, the dead band and the
      stick-slip jump, and whether the PRBS moves exceed the dead band
      (:func:`actuator_analysis`; ``warnings`` collects its findings);
    * with ``sample_period_s`` [s], the same distinguishability with the signatures
      sampled at that period, what it loses against the fine grid and the stem-friction
      lag per move in samples (:func:`_sampling`).
    """
    if not 0 < excitation_amp < 1:
        from rcatool.errors import ConfigError
        raise ConfigError(f"excitation amplitude = {excitation_amp!r}: must be in (0, 1) "
                          "(a fraction of the nominal command)")
    if sample_period_s is not None and not (math.isfinite(sample_period_s)
                                            and sample_period_s > 0):
        from rcatool.errors import ConfigError
        raise ConfigError(f"sample period = {sample_period_s!r} s: must be > 0")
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
    actuators = {}
    for v in plant.valves:
        actuators[v.name] = actuator_analysis(v, excitation_amp)
        slope = actuators[v.name]["flow_slope_m3_s_per_travel"]
        act[v.name] = bool(math.isfinite(slope) and slope * v.Aa != 0)
        vpoles[v.name] = [float(p.real) for p in valve_poles(v)]
    ppoles = sorted(float(e.real) for e in np.linalg.eigvals(process_jacobian(Tp, Tu, Fp, Fu, proc)))
    dist = {v.name: {ex: _distinguishability(plant, v.name, ex, excitation_amp)
                     for ex in ("constant", "prbs")}
            for v in plant.valves}
    return PlantCheck(
        operating_point={"Tp_degC": Tp, "Tu_degC": Tu, "Fp_m3_s": Fp, "Fu_m3_s": Fu,
                         "X1": vp.travel_nominal, "X2": vu.travel_nominal},
        relative_degrees=(1, 1), decoupling_matrix=D.tolist(), decoupling_condition=cond,
        decoupling_condition_scaled=cond_s, process_left_invertible=invertible,
        actuator_left_invertible=act, valve_poles=vpoles, process_poles=ppoles,
        distinguishability=dist, actuators=actuators, excitation_amp=excitation_amp,
        warnings=[w for a in actuators.values() for w in a["warnings"]],
        sample_period_s=sample_period_s,
        sampling={} if sample_period_s is None else _sampling(plant, sample_period_s,
                                                                excitation_amp))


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
                     "(SISO, relative degree 2, " + ("non-zero gain)" if ok else
                                                     "zero local gain at the operating point)"))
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
    lines.append("Valve characteristics and dry friction (model notes §7)")
    for name, a in chk.actuators.items():
        char = a["characteristic"] + (f" (R = {a['rangeability']:g})"
                                      if a["characteristic"] == "equal_percentage" else "")
        lines.append(f"  {name} valve: {char} characteristic, travel {a['travel_fraction']:.1%} "
                     f"at the nominal command; local gain dF/dX {a['slope_vs_linear']:.3g} x the "
                     f"linear valve's, relative gain (dF/F)/(dX/X) {a['relative_gain']:.3g}"
                     + ("" if a["characteristic"] == "linear" else
                        " (a linear-valve model would misfit every move)"))
        if a["static_friction_N"] > 0:
            lines.append(f"    dry friction Fc = {a['coulomb_friction_N']:.4g} N, Fs = "
                         f"{a['static_friction_N']:.4g} N: dead band {a['dead_band_percent']:.3g} % "
                         f"of travel, stick-slip jump {a['stick_slip_jump_percent']:.3g} %; a "
                         f"+-{chk.excitation_amp:.0%} command move asks for {a['move_percent']:.3g} % "
                         f"of travel, {a['move_reaching_stem']:.0%} of it reaches the stem")
        else:
            lines.append("    no dry friction (dead band 0 %)")
    for w in chk.warnings:
        lines.append(f"  WARNING: {w}")
    lines.append(f"Fault-cause distinguishability (linearised flow signatures over 40 s, dry "
                 f"friction left out; a pair is distinguishable when > {DISTINGUISH_LIMIT:.0%} of "
                 "one is unexplained by the best-scaled other)")
    for vname, by_ex in chk.distinguishability.items():
        for ex, res in by_ex.items():
            label = ("constant command" if ex == "constant"
                     else f"moving command (PRBS +-{chk.excitation_amp:.0%})")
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
    if chk.sample_period_s is not None:
        lines.extend(_format_sampling(chk))
    return "\n".join(lines)


def _format_sampling(chk: PlantCheck) -> list[str]:
    T = chk.sample_period_s
    lines = [f"Sampled every {T:g} s (the signatures' means over each sample period, as the "
             "fluid's heat balance sees the flow between samples)"]
    for vname, s in chk.sampling.items():
        for ex, res in s["distinguishability"].items():
            label = ("constant command" if ex == "constant"
                     else f"moving command (PRBS +-{chk.excitation_amp:.0%})")
            seps = [f"{p['causes'][0]}/{p['causes'][1]}" for p in res["pairs"]
                    if p["distinguishable"]]
            lines.append(f"  {vname} valve, {label}: still separable: "
                         + (", ".join(seps) if seps else "no pair"))
        for lost in s["lost"]:
            ex = "constant" if lost["excitation"] == "constant" else "moving"
            lines.append(f"    lost at {T:g} s ({ex} command): {lost['causes'][0]} vs "
                         f"{lost['causes'][1]} ({lost['unexplained_fine']:.1%} unexplained "
                         f"on the fine grid, {lost['unexplained_sampled']:.1%} sampled)")
        lag = s["friction_lag_per_move_s"]
        lines.append(f"    stem friction: a doubling adds {lag:.3g} s of lag to each move "
                     f"(mu/k), {s['friction_lag_samples']:.2g} sample"
                     + (": below one sample, a sensor lag of that size absorbs it"
                        if s["friction_below_one_sample"] else ""))
    return lines
