"""Command-line interface: thin click commands over the library.

Each command parses its options, calls one library function and renders the
result. Library errors (:mod:`rcatool.errors`) become messages on stderr and
the exit codes of the interface contract: 0 ran, 1 fault found with
``--fail-on-fault``, 2 bad arguments or configuration, 3 invalid input, 4
internal error. No traceback reaches the user unless ``RCATOOL_DEBUG=1``.
"""

from __future__ import annotations

import functools
import os
import sys

import click

from rcatool import __version__
from rcatool.errors import RcaError

EXIT_OK, EXIT_FAULT, EXIT_USAGE, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3, 4


def _fail(exc: BaseException, code: int) -> None:
    click.echo(f"rcatool: error: {exc}", err=True)
    sys.exit(code)


def handle_errors(func):
    """Turn library exceptions into a one-line message and the contract's exit code."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except RcaError as exc:
            if os.environ.get("RCATOOL_DEBUG") == "1":
                raise
            _fail(exc, exc.exit_code)
        except (click.exceptions.Exit, click.ClickException, click.Abort, SystemExit):
            raise
        except KeyboardInterrupt:
            click.echo("rcatool: interrupted", err=True)
            sys.exit(130)
        except Exception as exc:  # pragma: no cover - safety net
            if os.environ.get("RCATOOL_DEBUG") == "1":
                raise
            _fail(f"internal error ({type(exc).__name__}: {exc}); please report it "
                  "(set RCATOOL_DEBUG=1 for a traceback)", EXIT_INTERNAL)
    return wrapper


def plant_option(func):
    """``--plant FILE.toml``: override the embedded pilot configuration."""
    return click.option("--plant", "plant_path", type=click.Path(dir_okay=False),
                        default=None, metavar="FILE.toml",
                        help="Plant configuration (any subset of keys; default: the paper's "
                             "HEX pilot). See `rcatool plant show`.")(func)


def _load_plant(plant_path):
    from rcatool.plant import load_plant
    return load_plant(plant_path)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="rcatool")
def cli():
    """rcatool: which control valve is failing, why, since when, and how badly.

    Root-cause analysis of pneumatic control-valve faults on a heat-exchanger
    reactor, from logged temperatures and valve commands only (Zhang, Li,
    Cabassud & Dahhou 2017).
    """


# --------------------------------------------------------------------------- plant

@cli.group()
def plant():
    """Show and check the plant configuration."""


@plant.command("show")
@plant_option
@handle_errors
def plant_show(plant_path):
    """Print the effective plant configuration as TOML (accepted back by --plant)."""
    from rcatool.plant import plant_to_toml
    click.echo(plant_to_toml(_load_plant(plant_path)), nl=False)


@plant.command("check")
@plant_option
@click.option("--json", "as_json", is_flag=True, help="Print the analysis as JSON.")
@handle_errors
def plant_check(plant_path, as_json):
    """Invertibility analysis of the paper's §3 for this plant.

    Relative degrees, decoupling matrix and its conditioning at the nominal
    point, left-invertibility of both subsystems, time scales, and which fault
    causes are distinguishable under constant vs. moving commands.
    """
    from rcatool.analysis import check_plant, format_check
    chk = check_plant(_load_plant(plant_path))
    if as_json:
        import json
        click.echo(json.dumps(chk.to_dict(), indent=2))
    else:
        click.echo(format_check(chk))


# --------------------------------------------------------------------------- simulate

@cli.command()
@click.option("--scenario", type=click.Choice(["healthy", "case-a", "case-b", "custom"]),
              default="custom", show_default=True,
              help="Preset: healthy, the paper's case (a) or (b), or custom (faults from --fault).")
@click.option("--fault", "faults", multiple=True, metavar="VALVE:CAUSE:T0:CHANGE[:RAMP_S]",
              help="Inject a fault, e.g. process:pressure_drop:80:50e3 or "
                   "utility:spring_stiffness:60:1000:30 (30 s ramp). CHANGE is in the "
                   "parameter's SI unit (N s/m, Pa, Pa, N/m). Repeatable; added to the preset's.")
@click.option("--duration", type=float, default=None, help="Log length [s].")
@click.option("--rate", type=float, default=None, help="Sample rate [Hz] (default 10).")
@click.option("--noise", type=float, default=None, help="Temperature noise std [degC].")
@click.option("--noise-kind", type=click.Choice(["white", "ar2"]), default=None,
              help="White or AR(2)-coloured noise.")
@click.option("--excitation", type=click.Choice(["constant", "steps", "prbs", "sine"]),
              default=None, help="How the valve commands move.")
@click.option("--excitation-amp", type=float, default=None,
              help="Command amplitude, fraction of the nominal pc (default 0.1).")
@click.option("--excitation-period", type=float, default=None,
              help="Step dwell / PRBS clock / sine period [s] (default 20 / 5 / 30).")
@click.option("--resolution", type=float, default=None,
              help="Temperature quantisation [degC] (default none).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@click.option("--timestamps", type=click.Choice(["seconds", "datetime"]), default="seconds",
              show_default=True, help="Write time as float seconds or ISO timestamps (UTC).")
@click.option("--start", default=None, metavar="ISO",
              help="Timestamp of the first sample with --timestamps datetime.")
@click.option("--output", "-o", type=click.Path(dir_okay=False), required=True,
              metavar="F.parquet|F.csv|F.csv.gz", help="Log file to write (truth beside it).")
@plant_option
@handle_errors
def simulate(scenario, faults, duration, rate, noise, noise_kind, excitation, excitation_amp,
             excitation_period, resolution, seed, timestamps, start, output, plant_path):
    """Simulate a log of the plant with injected valve faults.

    Writes the log with the canonical columns and its ground truth (faults,
    true flows and valve travel) as F.truth.json and F.truth.parquet.
    """
    import dataclasses

    from rcatool import simulate as sim_mod
    plant_cfg = _load_plant(plant_path)
    base = sim_mod.Scenario() if scenario == "custom" else sim_mod.scenario_preset(scenario)
    over = {k: v for k, v in dict(duration=duration, rate=rate, noise=noise, noise_kind=noise_kind,
                                  excitation=excitation, excitation_amp=excitation_amp,
                                  excitation_period=excitation_period, resolution=resolution).items()
            if v is not None}
    extra = tuple(sim_mod.parse_fault(f) for f in faults)
    scen = dataclasses.replace(base, seed=seed, faults=base.faults + extra, **over)
    result = sim_mod.simulate(scen, plant_cfg)
    paths = sim_mod.write_simulation(result, output, timestamps=timestamps,
                                     start=start or sim_mod.DEFAULT_START)
    n = len(result.log)
    click.echo(f"wrote {paths[0]} ({n} rows, {scen.duration:g} s at {scen.rate:g} Hz, "
               f"{len(scen.faults)} fault(s)); truth: {paths[1]}, {paths[2]}", err=True)


def main():
    """Console-script entry point."""
    cli(prog_name="rcatool")


if __name__ == "__main__":  # pragma: no cover
    main()
