"""Plant parameters: the HEX pilot of the paper as an embedded default, TOML overrides.

Every command works with no configuration file: :func:`default_plant` is the
intensified heat-exchanger reactor of Zhang et al. (2017), §5, with the
corrections of the project's model notes (process constants, two pneumatic
control valves). ``--plant FILE.toml`` overrides any subset of it::

    name = "hex-pilot"

    [process]
    hA = 214.8        # overall heat-transfer coefficient x area [W/K]
    Tpi = 76.0        # process inlet temperature [degC]

    [valves.utility]
    dP = 600000.0     # nominal pressure drop across the valve [Pa]

Units are SI throughout, temperatures in degC; each key's unit is listed in
:data:`PROCESS_KEYS` and :data:`VALVE_KEYS` and printed by ``rcatool plant show``.

Beyond the paper's ideal valve (model notes §7), each valve may have an inherent
flow characteristic (``characteristic``, ``rangeability``) and dry stem friction
(``coulomb_friction``, ``static_friction``, Karnopp 1985); their defaults
(linear, no dry friction) are the paper's valve::

    [valves.utility]
    characteristic = "equal_percentage"   # or "linear" (default), "quick_opening"
    rangeability = 50.0                   # R of f(x) = R^(x - 1) [-], > 1
    coulomb_friction = 60.0               # Fc [N]: dead band 2 Fc / k of travel
    static_friction = 90.0                # Fs [N] >= Fc (default Fc): stick-slip jump (Fs - Fc) / k
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from rcatool.errors import ConfigError

__all__ = ["DATASHEET_SD",
    "ProcessParams", "ValveParams", "Plant", "VALVE_NAMES", "PROCESS_KEYS",
    "VALVE_KEYS", "CHARACTERISTICS", "default_plant", "load_plant", "plant_from_table",
    "plant_to_toml", "plant_to_table",
]

#: Valve names in paper order: valve 1 feeds the process fluid, valve 2 the utility fluid.
VALVE_NAMES: tuple[str, str] = ("process", "utility")

#: key -> (unit, meaning) of the ``[process]`` table.
PROCESS_KEYS: dict[str, tuple[str, str]] = {
    "hA": ("W/K", "overall heat-transfer coefficient x area"),
    "Vp": ("m^3", "process-fluid volume"),
    "Vu": ("m^3", "utility-fluid volume"),
    "rho_p": ("kg/m^3", "process-fluid density"),
    "rho_u": ("kg/m^3", "utility-fluid density"),
    "cp_p": ("J/(kg K)", "process-fluid specific heat"),
    "cp_u": ("J/(kg K)", "utility-fluid specific heat"),
    "Tpi": ("degC", "process inlet temperature (used when the log has no Tpi column)"),
    "Tui": ("degC", "utility inlet temperature (used when the log has no Tui column)"),
    "sensor_tau": ("s", "first-order temperature-sensor time constant (0 = ideal sensor)"),
}

#: key -> (unit, meaning) of each ``[valves.NAME]`` table.
VALVE_KEYS: dict[str, tuple[str, str]] = {
    "m": ("kg", "stem + plug mass"),
    "Aa": ("m^2", "diaphragm area"),
    "mu": ("N s/m", "stem friction coefficient"),
    "k": ("N/m", "spring stiffness"),
    "sg": ("-", "specific gravity of the fluid"),
    "dP": ("Pa", "pressure drop across the valve"),
    "Cv": ("m^3/(s Pa^0.5)", "valve coefficient: flow per unit stem travel per sqrt(dP/sg)"),
    "pc_nominal": ("Pa", "nominal pneumatic pressure command"),
    "pc_min": ("Pa", "lowest valid pneumatic pressure command"),
    "pc_max": ("Pa", "highest valid pneumatic pressure command"),
    "pc_offset": ("Pa", "command offset: the actuator acts on pc + pc_offset (a positioner zero "
                        "error, or a leak found by calibration)"),
    "characteristic": ("-", "inherent flow characteristic: \"linear\" (f = x), "
                            "\"equal_percentage\" (f = R^(x-1)) or \"quick_opening\" "
                            "(f = sqrt(x)) of the travel fraction x = X k / (Aa pc_max)"),
    "rangeability": ("-", "rangeability R of the equal-percentage characteristic (> 1)"),
    "coulomb_friction": ("N", "Coulomb (sliding) dry stem friction Fc: dead band 2 Fc / k of "
                              "travel (0 = none)"),
    "static_friction": ("N", "static (breakaway) stem friction Fs >= Fc (default Fc): "
                             "stick-slip jump (Fs - Fc) / k"),
}

#: Inherent valve characteristics (model notes §7), in kernel-code order (0, 1, 2).
CHARACTERISTICS: tuple[str, str, str] = ("linear", "equal_percentage", "quick_opening")

#: Valve keys whose values are strings (all others are numbers).
_STRING_VALVE_KEYS = ("characteristic",)


@dataclass(frozen=True)
class ProcessParams:
    """Process subsystem constants (model notes §1; Zhang et al. 2017, eq. 11).

    Attributes are in SI units, temperatures in degC; see :data:`PROCESS_KEYS`.
    """

    hA: float = 214.8
    Vp: float = 2.685e-5
    Vu: float = 1.141e-4
    rho_p: float = 1000.0
    rho_u: float = 1000.0
    cp_p: float = 4180.0
    cp_u: float = 4180.0
    Tpi: float = 76.0
    Tui: float = 15.6
    sensor_tau: float = 0.0

    @property
    def a(self) -> float:
        """Process-side heat-exchange rate a = hA / (rho_p cp_p Vp) [1/s] (eq. 11)."""
        return self.hA / (self.rho_p * self.cp_p * self.Vp)

    @property
    def b(self) -> float:
        """Utility-side heat-exchange rate b = hA / (rho_u cp_u Vu) [1/s] (eq. 11)."""
        return self.hA / (self.rho_u * self.cp_u * self.Vu)


@dataclass(frozen=True)
class ValveParams:
    """One pneumatic control valve (model notes §2, §7; Zhang et al. 2017, eq. 12).

    ``m X'' + mu X' + k X = Aa (pc + pc_offset)`` (minus the dry friction force when
    ``coulomb_friction`` / ``static_friction`` are set, see
    :mod:`rcatool.model.friction`) and ``F = Cv sqrt(dP/sg) X_full f(x)``, ``x = X /
    X_full`` (linear: ``F = Cv sqrt(dP/sg) X``, the paper's valve, see
    :func:`rcatool.model.actuator.travel_flow`); attributes in SI units, see
    :data:`VALVE_KEYS`. ``pc_offset`` (0 on a data sheet) is the command the
    actuator adds to the logged one: a positioner zero error, or a pneumatic leak
    already present when the plant was calibrated (a leak is a command offset,
    model notes §3).

    ``static_friction`` left at None means "equal to ``coulomb_friction``" (no
    stick-slip); it is resolved on construction, so the attribute is always a
    float afterwards. The new keys (characteristic, rangeability, frictions) are
    validated here, with the key, value and what is allowed in the message.

    ``x_full`` is not a plant-file key: None (always, for a plant's valve) means the full
    travel is ``Aa pc_max / k``. The diagnosis models a spring fault as a valve with another
    k; the trim's travel, hence the characteristic's ``X_full``, does not change with the
    spring, so such a model carries its nominal valve's full travel here (model notes §7:
    ``X_full`` from the nominal k).
    """

    name: str
    dP: float
    Cv: float
    pc_nominal: float
    pc_min: float
    pc_max: float
    m: float = 2.0
    Aa: float = 0.029
    mu: float = 1500.0
    k: float = 6089.0
    sg: float = 1.0
    pc_offset: float = 0.0
    characteristic: str = "linear"
    rangeability: float = 50.0
    coulomb_friction: float = 0.0
    static_friction: float | None = None
    x_full: float | None = None

    def __post_init__(self):
        if self.static_friction is None:
            object.__setattr__(self, "static_friction", self.coulomb_friction)
        _check_valve_extras(self, f"valves.{self.name}")

    @property
    def flow_gain(self) -> float:
        """Cv sqrt(dP/sg) [m^3/s per unit travel] (eq. 12): the flow per unit stem travel
        of a linear valve, and for every characteristic the full-open flow divided by
        ``travel_full`` (model notes §7)."""
        return self.Cv * math.sqrt(self.dP / self.sg)

    @property
    def travel_full(self) -> float:
        """Full travel ``X_full = Aa pc_max / k`` [model units] (model notes §7; nominal k,
        so the travel fraction is x = 0.5 at the nominal command when pc_max = 2 pc_nominal);
        ``x_full`` when set (a diagnosis model whose k a spring fault changed)."""
        if self.x_full is not None:
            return self.x_full
        return self.Aa * self.pc_max / self.k

    @property
    def travel_nominal(self) -> float:
        """Steady-state stem travel at the nominal command, X = Aa (pc + pc_offset) / k
        [model units]."""
        return self.Aa * (self.pc_nominal + self.pc_offset) / self.k

    @property
    def flow_nominal(self) -> float:
        """Steady-state flow at the nominal command [m^3/s], through the valve's
        characteristic (linear: ``Cv sqrt(dP/sg) X``, bit for bit the paper's value)."""
        if self.characteristic == "linear":
            return self.flow_gain * self.travel_nominal
        from rcatool.model.characteristic import travel_flow  # numba: loaded when needed
        return float(travel_flow(self.travel_nominal, self.flow_gain, self.travel_full,
                                 CHARACTERISTICS.index(self.characteristic),
                                 float(self.rangeability)))

    @property
    def command_column(self) -> str:
        """Log column holding this valve's command: ``pc1`` (process) or ``pc2`` (utility)."""
        return "pc1" if self.name == "process" else "pc2"


def _check_valve_extras(valve: "ValveParams", where: str) -> None:
    """Validate the characteristic and dry-friction keys of a valve (model notes §7)."""
    if not isinstance(valve.characteristic, str) or valve.characteristic not in CHARACTERISTICS:
        hint = ""
        if isinstance(valve.characteristic, str):
            close = difflib.get_close_matches(valve.characteristic, CHARACTERISTICS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"{where}.characteristic = {valve.characteristic!r}{hint}: expected "
                          f"one of {', '.join(repr(c) for c in CHARACTERISTICS)}")
    for key in ("rangeability", "coulomb_friction", "static_friction"):
        value = getattr(valve, key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ConfigError(f"{where}.{key} = {value!r}: expected a finite number")
    if not valve.rangeability > 1:
        raise ConfigError(f"{where}.rangeability = {valve.rangeability!r}: must be > 1 [-] "
                          "(the ratio of the largest to the smallest controllable flow; "
                          "30-50 is typical)")
    if valve.coulomb_friction < 0:
        raise ConfigError(f"{where}.coulomb_friction = {valve.coulomb_friction!r}: must be "
                          ">= 0 [N]")
    if valve.static_friction < valve.coulomb_friction:
        raise ConfigError(f"{where}.static_friction = {valve.static_friction!r}: must be >= "
                          f"coulomb_friction = {valve.coulomb_friction!r} [N] (breakaway "
                          "friction is never below sliding friction)")


@dataclass(frozen=True)
class Plant:
    """The whole plant: process constants, the two valves, and log-reading settings.

    ``log`` is the validated ``[log]`` table (column mapping and units, see
    :mod:`rcatool.io.logconfig`), kept as a plain mapping; ``calibration`` holds the
    provenance and fitted extras written by ``rcatool calibrate`` (free-form).
    """

    name: str = "hex-pilot"
    process: ProcessParams = field(default_factory=ProcessParams)
    valves: tuple[ValveParams, ValveParams] = field(default_factory=lambda: _default_valves())
    log: Mapping[str, Any] = field(default_factory=dict, hash=False)
    calibration: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def valve(self, name: str) -> ValveParams:
        """The valve called ``name`` (``"process"`` or ``"utility"``)."""
        for v in self.valves:
            if v.name == name:
                return v
        raise ConfigError(f"unknown valve {name!r}; expected one of {', '.join(VALVE_NAMES)}")

    def replace_valve(self, valve: ValveParams) -> "Plant":
        """A copy of this plant with ``valve`` substituted for the valve of the same name."""
        return dataclasses.replace(
            self, valves=tuple(valve if v.name == valve.name else v for v in self.valves))

    @property
    def config_sha256(self) -> str:
        """sha256 of the canonical TOML form of this configuration (hex)."""
        return hashlib.sha256(plant_to_toml(self).encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- defaults

#: Nominal operating point of the paper (§5.3): flows [m^3/s] from which Cv is derived.
#: Data-sheet uncertainty (1-sigma) of the model constants no calibration has seen:
#: relative for hA (fouling) and each valve's Cv (data-sheet tolerance), K for an
#: inlet temperature, s for the sensor lag (a thermowell's, an installation property no
#: data sheet states: lags of 1-5 s are common, model notes §7, and 1.5 s keeps 5 s within
#: the self-calibration's 4-sigma bound), and a fraction of the nominal command for a
#: command offset (a positioner's zero, or a leak the record begins with), and % of travel
#: for a valve's dry-friction dead band (a data sheet rarely states it; a healthy valve's
#: is a few tenths of a percent, model notes §7) and the ratio Fs / Fc of its static to its
#: Coulomb friction (1-1.5 on a healthy packing). Calibration starts from it
#: (identifiability, self-calibration's prior) and the decision rule uses it for the
#: nuisance parameters a calibration did not determine.
DATASHEET_SD = {"hA": 0.10, "Cv": 0.10, "inlet": 1.0, "sensor_tau": 1.5, "pc_offset": 0.02,
                "dead_band": 0.5, "friction_ratio": 0.5}

_NOMINAL_FLOW = {"process": 4.17e-6, "utility": 4.22e-5}
_NOMINAL = {"process": dict(pc_nominal=1.2e6, dP=60e3), "utility": dict(pc_nominal=1.0e6, dP=0.6e6)}


def _derived_cv(flow: float, pc: float, dP: float, m_aa: float = 0.029, k: float = 6089.0,
                sg: float = 1.0) -> float:
    """Cv such that the nominal flow holds at steady state X = Aa pc / k (model notes §2)."""
    return flow / (math.sqrt(dP / sg) * (m_aa * pc / k))


def _default_valves() -> tuple[ValveParams, ValveParams]:
    out = []
    for name in VALVE_NAMES:
        nom = _NOMINAL[name]
        out.append(ValveParams(
            name=name, dP=nom["dP"], pc_nominal=nom["pc_nominal"],
            Cv=_derived_cv(_NOMINAL_FLOW[name], nom["pc_nominal"], nom["dP"]),
            pc_min=0.0, pc_max=2.0 * nom["pc_nominal"]))
    return tuple(out)  # type: ignore[return-value]


def default_plant() -> Plant:
    """The paper's HEX pilot (model notes §1-2), the configuration used when none is given."""
    return Plant()


# --------------------------------------------------------------------------- TOML in

_TOP_KEYS = ("name", "process", "valves", "log", "calibration")


def _unknown(key: str, allowed: Any, where: str) -> ConfigError:
    hint = difflib.get_close_matches(key, list(allowed), n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    return ConfigError(f"{where}: unknown key {key!r}{extra}; allowed keys: {', '.join(allowed)}")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r}: expected a number")
    if not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: expected a finite number")
    return float(value)


def _positive(value: float, where: str) -> None:
    if value <= 0:
        raise ConfigError(f"{where} = {value!r}: must be > 0")


def _process_from(table: Mapping[str, Any], base: ProcessParams) -> ProcessParams:
    if not isinstance(table, Mapping):
        raise ConfigError(f"[process] must be a table, got {table!r}")
    vals = {}
    for key, value in table.items():
        if key not in PROCESS_KEYS:
            raise _unknown(key, PROCESS_KEYS, "[process]")
        vals[key] = _number(value, f"process.{key}")
    proc = dataclasses.replace(base, **vals)
    for key in ("hA", "Vp", "Vu", "rho_p", "rho_u", "cp_p", "cp_u"):
        _positive(getattr(proc, key), f"process.{key}")
    if proc.sensor_tau < 0:
        raise ConfigError(f"process.sensor_tau = {proc.sensor_tau!r}: must be >= 0 [s]")
    if proc.Tpi == proc.Tui:
        raise ConfigError(
            f"process.Tpi = process.Tui = {proc.Tpi!r}: the inlet temperatures must differ, "
            "otherwise no heat is exchanged and the flows cannot be reconstructed")
    return proc


def _valve_from(name: str, table: Mapping[str, Any], base: ValveParams) -> ValveParams:
    where = f"valves.{name}"
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{where}] must be a table, got {table!r}")
    vals = {}
    for key, value in table.items():
        if key not in VALVE_KEYS:
            raise _unknown(key, VALVE_KEYS, f"[{where}]")
        if key in _STRING_VALVE_KEYS:
            if not isinstance(value, str):
                raise ConfigError(f"{where}.{key} = {value!r}: expected a string, one of "
                                  f"{', '.join(repr(c) for c in CHARACTERISTICS)}")
            vals[key] = value
        else:
            vals[key] = _number(value, f"{where}.{key}")
    if "coulomb_friction" in vals and "static_friction" not in vals:
        vals["static_friction"] = vals["coulomb_friction"]  # Fs defaults to Fc: no stick-slip
    valve = dataclasses.replace(base, **vals)
    for key in ("m", "Aa", "k", "sg", "dP", "Cv", "pc_nominal"):
        _positive(getattr(valve, key), f"{where}.{key}")
    if valve.mu < 0:
        raise ConfigError(f"{where}.mu = {valve.mu!r}: must be >= 0 [N s/m]")
    if not valve.pc_min < valve.pc_max:
        raise ConfigError(f"{where}.pc_min = {valve.pc_min!r}, pc_max = {valve.pc_max!r}: "
                          "expected pc_min < pc_max [Pa]")
    if not valve.pc_min <= valve.pc_nominal <= valve.pc_max:
        raise ConfigError(f"{where}.pc_nominal = {valve.pc_nominal!r}: must lie within "
                          f"[pc_min, pc_max] = [{valve.pc_min!r}, {valve.pc_max!r}] [Pa]")
    return valve


def plant_from_table(table: Mapping[str, Any], base: Plant | None = None) -> Plant:
    """Build a :class:`Plant` from a parsed TOML table, overriding ``base`` (default: the pilot).

    Raises
    ------
    ConfigError
        Naming the key, the bad value and what is allowed.
    """
    base = base or default_plant()
    for key in table:
        if key not in _TOP_KEYS:
            raise _unknown(key, _TOP_KEYS, "top level")
    name = table.get("name", base.name)
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"name = {name!r}: expected a non-empty string")
    process = _process_from(table.get("process", {}), base.process)
    valves_t = table.get("valves", {})
    if not isinstance(valves_t, Mapping):
        raise ConfigError(f"[valves] must be a table of valve tables, got {valves_t!r}")
    for vname in valves_t:
        if vname not in VALVE_NAMES:
            raise _unknown(vname, VALVE_NAMES, "[valves]")
    valves = tuple(_valve_from(v.name, valves_t.get(v.name, {}), v) for v in base.valves)
    log = table.get("log", base.log)
    if not isinstance(log, Mapping):
        raise ConfigError(f"[log] must be a table, got {log!r}")
    log = _validated_log(dict(log))
    calibration = table.get("calibration", base.calibration)
    if not isinstance(calibration, Mapping):
        raise ConfigError(f"[calibration] must be a table, got {calibration!r}")
    return Plant(name=name, process=process, valves=valves, log=log,
                 calibration=dict(calibration))


def _validated_log(table: dict) -> dict:
    """Validate the ``[log]`` table with :mod:`rcatool.io.logconfig` and return it normalised."""
    if not table:
        return {}
    from rcatool.io.logconfig import parse_log_table  # lower layer, imported lazily
    return parse_log_table(table).to_table()


def load_plant(path: str | Path | None) -> Plant:
    """Read a plant TOML file (any subset of keys) over the default pilot; None -> default.

    Raises
    ------
    ConfigError
        The file is missing, not TOML, or holds an invalid value.
    """
    if path is None:
        return default_plant()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read plant file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a UTF-8 text file; expected a TOML plant file") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    try:
        return plant_from_table(table)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


# --------------------------------------------------------------------------- TOML out

def plant_to_table(plant: Plant) -> dict[str, Any]:
    """The plant as a plain nested dict, in the layout :func:`plant_from_table` reads."""
    table: dict[str, Any] = {"name": plant.name}
    table["process"] = {k: getattr(plant.process, k) for k in PROCESS_KEYS}
    table["valves"] = {v.name: {k: getattr(v, k) for k in VALVE_KEYS} for v in plant.valves}
    if plant.log:
        table["log"] = dict(plant.log)
    if plant.calibration:
        table["calibration"] = dict(plant.calibration)
    return table


def _toml_value(value: Any) -> str:
    if hasattr(value, "item") and not isinstance(value, (list, tuple, dict)):
        value = value.item()  # numpy scalars -> Python numbers
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return '"' + "".join(_toml_char(c) for c in value) + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise ConfigError(f"cannot write {value!r} ({type(value).__name__}) to TOML")


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r",
                 "\b": "\\b", "\f": "\\f"}


def _toml_char(c: str) -> str:
    """One character of a TOML basic string: quotes, backslash and control characters escaped."""
    if c in _TOML_ESCAPES:
        return _TOML_ESCAPES[c]
    if ord(c) < 0x20 or ord(c) == 0x7F:
        return f"\\u{ord(c):04x}"
    return c


def _toml_key(key: str) -> str:
    # TOML bare keys are ASCII letters, digits, "_" and "-" only; anything else is quoted
    ok = key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key)
    return key if ok else _toml_value(key)


def _emit_table(lines: list[str], header: str, table: Mapping[str, Any],
                units: Mapping[str, tuple[str, str]] | None = None) -> None:
    scalars = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
    nested = {k: v for k, v in table.items() if isinstance(v, Mapping)}
    if header:
        lines.append("")
        lines.append(f"[{header}]")
    for key, value in scalars.items():
        line = f"{_toml_key(key)} = {_toml_value(value)}"
        if units and key in units:
            unit, meaning = units[key]
            line = f"{line:<34} # {meaning} [{unit}]"
        lines.append(line)
    for key, value in nested.items():
        _emit_table(lines, f"{header}.{_toml_key(key)}" if header else _toml_key(key), value)


def plant_to_toml(plant: Plant) -> str:
    """The effective configuration as TOML that ``--plant`` accepts back (round trip).

    Each value is written with full float precision and its unit in a comment.
    """
    table = plant_to_table(plant)
    lines = ["# rcatool plant configuration", f"name = {_toml_value(table['name'])}"]
    _emit_table(lines, "process", table["process"], PROCESS_KEYS)
    for vname, vt in table["valves"].items():
        _emit_table(lines, f"valves.{vname}", vt, VALVE_KEYS)
    for extra in ("log", "calibration"):
        if extra in table:
            _emit_table(lines, extra, table[extra])
    return "\n".join(lines) + "\n"
