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

from rcatool.version import __version__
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
    from rcatool.model.plant import load_plant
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
    from rcatool.model.plant import plant_to_toml
    click.echo(plant_to_toml(_load_plant(plant_path)), nl=False)


@plant.command("check")
@plant_option
@click.option("--json", "as_json", is_flag=True, help="Print the analysis as JSON.")
@click.option("--excitation-amp", type=float, default=0.1, show_default=True, metavar="FRACTION",
              help="Amplitude of the moving (PRBS) command of the analysis, a fraction of the "
                   "nominal command; also the move compared with each valve's dead band.")
@click.option("--sample-period", type=float, default=None, metavar="SECONDS",
              help="Also say what a log sampled every SECONDS (e.g. a 1-s historian export) "
                   "can still separate: the signatures sampled at that period.")
@handle_errors
def plant_check(plant_path, as_json, excitation_amp, sample_period):
    """Invertibility analysis of the paper's §3 for this plant.

    Relative degrees, decoupling matrix and its conditioning at the nominal
    point, left-invertibility of both subsystems, time scales, each valve's
    characteristic (local and relative gain) and dry friction (dead band,
    stick-slip jump, whether the command moves exceed the dead band), and which
    fault causes are distinguishable under constant vs. moving commands (and, with
    --sample-period, at that sampling).
    """
    from rcatool.model.check import check_plant, format_check
    chk = check_plant(_load_plant(plant_path), excitation_amp=excitation_amp,
                      sample_period_s=sample_period)
    if as_json:
        import json
        click.echo(json.dumps(chk.to_dict(), indent=2))
    else:
        click.echo(format_check(chk))


# --------------------------------------------------------------------------- simulate

#: Slow-drift tracking choice of diagnose and batch (rcatool.signal.drift).
drift_option = click.option(
    "--drift-model", type=click.Choice(["auto", "trend", "level", "inlet"]), default="auto",
    show_default=True,
    help="Slow-drift tracking of the residuals: 'trend' follows a wandering unlogged inlet "
         "temperature (and slow ramps with it: an incipient fault is then seen at its onset "
         "and end), 'inlet' as trend, and takes the temperature residual's drift for an inlet "
         "offset whose effect follows the flow at every command move (move-test alarms are "
         "then judged beyond such a drift), 'level' only offsets (ramps stay visible; a "
         "wander alarms); 'auto' = level when the log has both Tpi and Tui, else inlet.")

#: How the logged commands behave between samples (rcatool.model.replay.command_ramps).
timing_option = click.option(
    "--command-timing", type=click.Choice(["auto", "held", "ramp"]), default="auto",
    show_default=True,
    help="The logged commands between samples: 'held' (the log is recorded on the "
         "controller's clock: a command changes at its sample), 'ramp' (each sample is the "
         "command after a change at an unknown time in the period before it, as in a "
         "historian export: the replays take the straight line between samples, its "
         "expected path); 'auto' = the path of the plant file's stored calibration, else "
         "ramp when the sample period exceeds 0.5 s unless the baseline's readings show "
         "the moves at their samples.")


@cli.command()
@click.option("--scenario", type=click.Choice(["healthy", "case-a", "case-b", "custom"]),
              default="custom", show_default=True,
              help="Preset: healthy, the paper's case (a) or (b), or custom (faults from --fault).")
@click.option("--fault", "faults", multiple=True, metavar="VALVE:CAUSE:T0:CHANGE[:RAMP_S]",
              help="Inject a fault, e.g. process:pressure_drop:80:50e3 or "
                   "utility:spring_stiffness:60:1000:30 (30 s ramp). CAUSE is stem_friction, "
                   "pressure_drop, pneumatic_leak, spring_stiffness or stiction (dry friction: "
                   "a change of the Coulomb friction Fc, simulated only, not yet diagnosed). "
                   "CHANGE is in the parameter's SI unit (N s/m, Pa, Pa, N/m, N). Repeatable; "
                   "added to the preset's.")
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
@click.option("--mismatch", type=int, default=None, metavar="SEED",
              help="Simulate a true plant off its nominal model: hA and each valve's Cv "
                   "-5..+5 %, inlet temperatures -0.5..+0.5 degC, sensor lag 0.3-1.5 s, drawn "
                   "with this seed (recorded in the truth file).")
@click.option("--sensor-tau", type=float, default=None, metavar="S",
              help="True temperature-sensor time constant [s] (overrides --mismatch's).")
@click.option("--inlet-wander", type=float, default=None, metavar="DEGC",
              help="Slow wander of the true inlet temperatures, peak amplitude [degC].")
@click.option("--inlet-wander-period", type=float, default=600.0, show_default=True,
              metavar="S", help="Main period of the inlet wander [s].")
@click.option("--controller", type=click.Choice(["none", "pi"]), default="none",
              show_default=True,
              help="none: open loop (both commands from the excitation); pi: a discrete PI "
                   "controller holds the measured Tp (the logged reading: sensor lag, noise "
                   "and resolution included) at --setpoint by moving pc2, the logged pc2 "
                   "being its output; direct acting (Tp above the set-point opens the cooling "
                   "valve), output clipped to the utility valve's [pc_min, pc_max] with "
                   "anti-windup.")
@click.option("--setpoint", default=None, metavar="T0:DEGC,T1:DEGC",
              help="Tp set-point schedule with --controller pi, piecewise constant, e.g. "
                   "'100:24.0,400:24.5' [s:degC] (default: the initial steady Tp).")
@click.option("--kp", type=float, default=None, metavar="PA_PER_K",
              help="Controller gain [Pa/K], > 0 (default: SIMC tuning from the plant's "
                   "linearised model, 4.0e5 Pa/K on the default pilot; recorded in the truth "
                   "file).")
@click.option("--ti", type=float, default=None, metavar="S",
              help="Controller integral time [s] (default: SIMC, 3.26 s on the default pilot).")
@click.option("--controller-period", type=float, default=1.0, show_default=True, metavar="S",
              help="Controller sample period [s], a multiple of 1/rate.")
@click.option("--operator-steps", default=None, metavar="T0:PA,T1:PA",
              help="Process-valve command pc1 as a piecewise-constant schedule, e.g. "
                   "'120:1.3e6,300:1.1e6' [s:Pa], the nominal command before the first "
                   "entry (replaces the excitation of pc1).")
@click.option("--timestamps", type=click.Choice(["seconds", "datetime"]), default="seconds",
              show_default=True, help="Write time as float seconds or ISO timestamps (UTC).")
@click.option("--start", default=None, metavar="ISO",
              help="Timestamp of the first sample with --timestamps datetime.")
@click.option("--output", "-o", type=click.Path(dir_okay=False), required=True,
              metavar="F.parquet|F.csv|F.csv.gz", help="Log file to write (truth beside it).")
@plant_option
@handle_errors
def simulate(scenario, faults, duration, rate, noise, noise_kind, excitation, excitation_amp,
             excitation_period, resolution, seed, mismatch, sensor_tau, inlet_wander,
             inlet_wander_period, controller, setpoint, kp, ti, controller_period,
             operator_steps, timestamps, start, output, plant_path):
    """Simulate a log of the plant with injected valve faults, open or closed loop.

    Writes the log with the canonical columns and its ground truth (faults,
    true flows and valve travel, the controller's set-point and gains) as
    F.truth.json and F.truth.parquet.
    """
    import dataclasses

    from rcatool.model import simulate as sim_mod
    from rcatool.model.control import parse_schedule
    if controller == "none":
        for name, value in (("--setpoint", setpoint), ("--kp", kp), ("--ti", ti)):
            if value is not None:
                raise click.BadParameter("needs --controller pi", param_hint=name)
    plant_cfg = _load_plant(plant_path)
    base = sim_mod.Scenario() if scenario == "custom" else sim_mod.scenario_preset(scenario)
    over = {k: v for k, v in dict(duration=duration, rate=rate, noise=noise, noise_kind=noise_kind,
                                  excitation=excitation, excitation_amp=excitation_amp,
                                  excitation_period=excitation_period, resolution=resolution).items()
            if v is not None}
    extra = tuple(sim_mod.parse_fault(f) for f in faults)
    loop = dict(controller=controller, kp=kp, ti=ti, controller_period=controller_period)
    if setpoint is not None:
        loop["setpoint"] = parse_schedule(setpoint, "--setpoint", "degC")
    if operator_steps is not None:
        loop["operator_steps"] = parse_schedule(operator_steps, "--operator-steps", "Pa")
    scen = dataclasses.replace(base, seed=seed, faults=base.faults + extra, **over, **loop)
    true_plant, info = plant_cfg, {}
    if mismatch is not None:
        true_plant, info = sim_mod.mismatched_plant(plant_cfg, mismatch)
    if sensor_tau is not None:
        if sensor_tau < 0:
            raise click.BadParameter("must be >= 0 s", param_hint="--sensor-tau")
        true_plant = dataclasses.replace(true_plant, process=dataclasses.replace(
            true_plant.process, sensor_tau=sensor_tau))
    inlet = None
    if inlet_wander:
        import numpy as np
        n = int(round(scen.duration * scen.rate)) + 1
        inlet = sim_mod.wandering_inlet(n, 1.0 / scen.rate, true_plant.process.Tpi,
                                        true_plant.process.Tui, inlet_wander,
                                        inlet_wander_period, np.random.default_rng(seed + 7919))
    result = sim_mod.simulate(scen, true_plant, inlet=inlet)
    if info:
        result.meta["mismatch"] = {k: (float(v) if hasattr(v, "__float__") else v)
                                   for k, v in info.items()}
    paths = sim_mod.write_simulation(result, output, timestamps=timestamps,
                                     start=start or sim_mod.DEFAULT_START)
    n = len(result.log)
    loop_text = "" if not scen.closed_loop else (
        f", closed loop: PI kp = {result.meta['controller']['kp_Pa_per_K']:.4g} Pa/K, "
        f"ti = {result.meta['controller']['ti_s']:.4g} s")
    click.echo(f"wrote {paths[0]} ({n} rows, {scen.duration:g} s at {scen.rate:g} Hz, "
               f"{len(scen.faults)} fault(s){loop_text}); truth: {paths[1]}, {paths[2]}",
               err=True)


# --------------------------------------------------------------------------- diagnose

def log_options(func):
    """Options shared by every command that reads logs."""
    func = click.option("--map", "maps", multiple=True, metavar="CANONICAL=SOURCE",
                        help="Map a canonical column onto a column or historian tag of the "
                             "log, e.g. --map Tp=TI-101.PV (repeatable; overrides [log] in "
                             "the plant file).")(func)
    func = click.option("--tz", default=None, metavar="ZONE",
                        help="Time zone of naive timestamps (default UTC), e.g. Europe/Paris.")(func)
    func = click.option("--time-format", "time_format", default=None, metavar="FORMAT",
                        help="strftime format of text timestamps (overrides [log] "
                             "time_format), e.g. '%m/%d/%Y %I:%M:%S %p' or "
                             "'%d.%m.%Y %H:%M:%S'. Default: ISO 8601, else the US or "
                             "European style found in the data.")(func)
    return func


def _mapping(maps) -> dict[str, str]:
    from rcatool.io.logconfig import parse_map_option
    return dict(parse_map_option(m) for m in maps)


@cli.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...")
@plant_option
@log_options
@click.option("--stream/--no-stream", "stream", default=None,
              help="Read the log in chunks in bounded memory (default: on for records of more "
                   "than 200 000 rows or several files). Memory only: the diagnosis is the "
                   "same either way.")
@click.option("--concat", is_flag=True,
              help="Treat the LOG files (or the log files under LOG directories, in name "
                   "order) as one continuous record; implies --stream.")
@click.option("--chunk-rows", type=click.IntRange(min=1000), default=None, metavar="N",
              help="Rows per chunk when streaming (default 500000; memory grows with it, the "
                   "verdicts do not change).")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar on stderr.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the JSON report on stdout (and nothing else there).")
@click.option("--baseline-until", type=float, default=None, metavar="SECONDS",
              help="End of the healthy baseline window [s since the first sample] "
                   "(default: the first 25 % of the log, 10 s to 1 h).")
@click.option("--false-alarm-rate", type=float, default=None, metavar="PER_HOUR",
              help="Target false alarms per hour of log per valve (default 0.001).")
@click.option("--fail-on-fault", is_flag=True, help="Exit 1 when a fault is found.")
@click.option("--output", "-o", "output_dir", type=click.Path(file_okay=False), default=None,
              metavar="DIR", help="Write the reports into DIR: report.json (as --json), "
                                  "report.md (+ figures/*.svg) and report.html "
                                  "(self-contained, opens offline).")
@click.option("--format", "formats", multiple=True, metavar="json,md,html",
              help="With --output: which reports to write (comma list or repeatable; "
                   "default all three).")
@click.option("--self-calibrate/--no-calibrate", "self_calibrate", default=True,
              show_default=True,
              help="Calibrate the plant on the log's own healthy baseline first (hA, flow "
                   "gains, unlogged inlet temperatures, sensor lag: only what the baseline "
                   "identifies, and only values more than 3 sigma off nominal). Skipped when "
                   "--plant carries a stored calibration (`rcatool calibrate` on a longer "
                   "healthy log is more accurate).")
@drift_option
@timing_option
@handle_errors
def diagnose(logs, plant_path, maps, tz, time_format, stream, concat, chunk_rows, quiet, as_json,
             baseline_until, false_alarm_rate, fail_on_fault, output_dir, formats,
             self_calibrate, drift_model, command_timing):
    """Diagnose both valves of one log: which valve, why, since when, how badly.

    LOG is a .csv, .csv.gz or .parquet file with the columns time, Tp, Tu, pc1,
    pc2 (or mapped onto them with --map / the plant file's [log] table). Every
    fault episode is reported: onset, detection, return to healthy, cause, size
    and its trend. A long record (months of history) is read in chunks.
    """
    import dataclasses

    from rcatool.diagnosis.detection import DetectionSettings
    from rcatool.diagnosis.settings import DiagnoseSettings
    from rcatool.engine.api import diagnose as run
    from rcatool.report.json import report_json
    from rcatool.report.text import summary_text, use_colour
    from rcatool.report.writer import parse_formats, write_reports
    try:
        chosen = parse_formats(formats)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--format") from None
    if formats and output_dir is None:
        raise click.BadParameter("needs --output DIR", param_hint="--format")
    settings = DiagnoseSettings(baseline_until_s=baseline_until, calibrate=self_calibrate,
                                drift_model=drift_model, command_timing=command_timing)
    if false_alarm_rate is not None:
        if not false_alarm_rate > 0:
            raise click.BadParameter("must be > 0", param_hint="--false-alarm-rate")
        settings = dataclasses.replace(settings, detection=DetectionSettings(
            false_alarm_rate_per_h=false_alarm_rate))
    paths = _record_paths(logs, concat)
    if stream is None:
        stream = concat or len(paths) > 1 or _long_record(paths)
    if len(paths) > 1 and not stream:
        raise click.BadParameter("several logs are one record only when streamed: drop "
                                 "--no-stream", param_hint="LOG")
    if stream:
        result = _run_stream(paths, _load_plant(plant_path), settings, _mapping(maps), tz,
                             time_format, chunk_rows, quiet)
    else:
        result = run(paths[0], _load_plant(plant_path), settings, mapping=_mapping(maps), tz=tz,
                     time_format=time_format)
    report = result.to_report()
    if output_dir is not None:
        try:
            paths = write_reports(result, output_dir, chosen)
        except OSError as exc:  # unwritable DIR: a bad argument (exit 2)
            from rcatool.errors import ConfigError
            raise ConfigError(f"--output {output_dir}: could not write the reports ({exc}); "
                              "nothing was written") from None
        except Exception as exc:
            from rcatool.errors import InternalError
            if os.environ.get("RCATOOL_DEBUG") == "1":
                raise
            raise InternalError(f"could not write the reports to {output_dir} "
                                f"({type(exc).__name__}: {exc}); nothing was written") from None
        pages = [str(p) for p in paths if p.parent.name != "figures"]
        n_figs = len(paths) - len(pages)
        click.echo(f"wrote {', '.join(pages)}" + (f" and {n_figs} figure(s)" if n_figs else ""),
                   err=True)
    if as_json:
        click.echo(report_json(report), nl=False)
    else:
        click.echo(summary_text(report, colour=use_colour(sys.stdout)))
    if fail_on_fault and result.any_fault:
        sys.exit(EXIT_FAULT)


#: Records with more rows than this are read in chunks by default (5.5 h at 10 Hz:
#: memory, not the diagnosis, is what changes) ...
STREAM_AUTO_ROWS = 200_000
#: ... and text logs larger than this [bytes] (about 200 000 rows of 6 columns).
STREAM_AUTO_BYTES = 12_000_000


def _record_paths(logs, concat: bool) -> list[str]:
    """The files of the record, in order: LOGs as given, directories expanded with --concat."""
    from rcatool.errors import InputError
    if not concat:
        if len(logs) > 1:
            raise click.BadParameter("one LOG, or several with --concat", param_hint="LOG")
        if os.path.isdir(logs[0]):
            raise click.BadParameter(f"{logs[0]} is a directory: give --concat to read its "
                                     "files as one record", param_hint="LOG")
        return [logs[0]]
    from rcatool.io.inputs import discover
    found = discover(logs)
    missing = [f.path for f in found if not f.exists]
    if missing:
        raise InputError("file not found", path=str(missing[0]))
    files = sorted(str(f.path) for f in found)
    if not files:
        raise InputError("no log files (*.parquet, *.csv, *.csv.gz) found", path=logs[0])
    return files


def _long_record(paths) -> bool:
    """True when the record is long enough to stream by default."""
    from rcatool.io.chunks import count_rows
    try:
        n = count_rows(paths)
    except Exception:   # unreadable: let the reader report it
        return False
    if n is not None:
        return n > STREAM_AUTO_ROWS
    return sum(os.path.getsize(p) for p in paths if os.path.exists(p)) > STREAM_AUTO_BYTES


def _run_stream(paths, plant, settings, mapping, tz, time_format, chunk_rows, quiet):
    """Streamed diagnosis with a progress bar (rows done, rate, ETA) on stderr."""
    from rcatool.engine.progress import Progress
    from rcatool.engine.api import StreamSettings, diagnose_stream
    ss = StreamSettings(**({"chunk_rows": chunk_rows} if chunk_rows else {}))
    bar = None

    def progress(done, total):
        nonlocal bar
        if bar is None:
            bar = Progress(total or 0, label="rows", quiet=quiet)
        bar.set(done)

    try:
        return diagnose_stream(paths, plant, settings, ss, mapping=mapping, tz=tz,
                               time_format=time_format, progress=progress)
    finally:
        if bar is not None:
            bar.close()


# --------------------------------------------------------------------------- batch

@cli.command()
@click.argument("inputs", nargs=-1, required=True, metavar="INPUT...")
@click.option("--output", "-o", "output", type=click.Path(file_okay=False), required=True,
              metavar="DIR", help="Output directory: reports/, summary.parquet, summary.csv, "
                                  "index.html, manifest.json.")
@plant_option
@log_options
@click.option("--format", "formats", multiple=True, metavar="LIST",
              help="Report formats per unit, a comma list of json, md, html (default: all, "
                   "as diagnose --output).")
@click.option("--window", default=None, metavar="DURATION",
              help="Cut each log into overlapping windows of this length (1h, 1d, 30min, "
                   "600s) and diagnose each on its own.")
@click.option("--overlap", default=None, metavar="DURATION",
              help="Overlap of consecutive windows (default: the window's baseline + "
                   "warm-up + fit window + 60 s, at least 3 min).")
@click.option("--baseline-until", type=float, default=None, metavar="SECONDS",
              help="End of the healthy baseline [s since the first sample of each log, or "
                   "of each window with --window] (default: 25 % of it, 10 s to 1 h).")
@click.option("--false-alarm-rate", type=float, default=None, metavar="PER_HOUR",
              help="Target false alarms per hour of log per valve (default 0.001).")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=None, metavar="N",
              help="Local worker processes (default: the CPUs available).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="Run units on local processes or a Dask cluster.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler, e.g. tcp://10.0.0.5:8786 (with --executor dask; default: "
                   "a LocalCluster of -j workers).")
@click.option("--resume", is_flag=True,
              help="Skip units an earlier run into DIR completed with the same input, "
                   "version and settings.")
@click.option("--stream", is_flag=True,
              help="Read each file (or window) in chunks in bounded memory, for long files; the "
                   "diagnosis is the same as without it.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar and no final line.")
@drift_option
@timing_option
@handle_errors
def batch(inputs, output, plant_path, maps, tz, time_format, formats, window, overlap, baseline_until,
          false_alarm_rate, jobs, executor, scheduler, resume, stream, quiet, drift_model,
          command_timing):
    """Diagnose many logs, in parallel, into one output directory.

    INPUT is a log file, a glob, a directory (searched recursively for *.parquet,
    *.csv, *.csv.gz; *.truth.* files and rcatool outputs are skipped) or a
    hive-partitioned dataset (plant/date=2026-03-01/part-0.parquet: the partition
    values go into the summary). A bad log never stops the batch: it gets a row
    with status "error". Exit status: 0 every input processed; 3 some inputs were
    refused (see the error column of the summary); 4 a worker crashed or an
    internal error occurred; 2 bad arguments.
    """
    import dataclasses

    from rcatool.engine.batch import parse_duration, run_batch
    from rcatool.diagnosis.detection import DetectionSettings
    from rcatool.errors import ConfigError
    from rcatool.diagnosis.settings import DiagnoseSettings
    if scheduler and executor != "dask":
        raise click.BadParameter("needs --executor dask", param_hint="--scheduler")
    try:
        window_s = parse_duration(window) if window is not None else None
        overlap_s = None
        if overlap is not None:
            overlap_s = 0.0 if overlap.strip() in ("0", "0s") else parse_duration(overlap)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="--window/--overlap") from None
    if overlap_s is not None and window_s is None:
        raise click.BadParameter("needs --window", param_hint="--overlap")
    settings = DiagnoseSettings(baseline_until_s=None if window_s else baseline_until,
                                drift_model=drift_model, command_timing=command_timing)
    if false_alarm_rate is not None:
        if not false_alarm_rate > 0:
            raise click.BadParameter("must be > 0", param_hint="--false-alarm-rate")
        settings = dataclasses.replace(settings, detection=DetectionSettings(
            false_alarm_rate_per_h=false_alarm_rate))
    result = run_batch(inputs, output, plant=_load_plant(plant_path), settings=settings,
                       mapping=_mapping(maps), tz=tz, time_format=time_format,
                       formats=formats or None,
                       window_s=window_s, overlap_s=overlap_s,
                       baseline_s=baseline_until if window_s else None, jobs=jobs,
                       executor=executor, scheduler=scheduler, resume=resume, quiet=quiet,
                       stream=stream)
    if not quiet:
        c = result.counts
        resumed = f", {result.skipped} from an earlier run" if result.skipped else ""
        click.echo(f"rcatool batch: {result.units} unit(s){resumed}: {c['faulty']} faulty, "
                   f"{c['healthy']} healthy, {c['undetermined']} undetermined, "
                   f"{c['error']} error(s) in {result.elapsed_s:.1f} s; "
                   f"summary: {result.files['summary_csv']}, index: {result.files['index']}",
                   err=True)
    sys.exit(result.exit_code)


# --------------------------------------------------------------------------- calibrate

def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise click.BadParameter(f"{text!r}: expected START:END in seconds, e.g. 0:600",
                                 param_hint="--window") from None
    if not a < b:
        raise click.BadParameter(f"{text!r}: START must be before END", param_hint="--window")
    return a, b


@cli.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--output", "-o", required=True, type=click.Path(dir_okay=False),
              metavar="PLANT.toml", help="Calibrated plant file to write (accepted by --plant).")
@click.option("--window", "windows", multiple=True, metavar="START:END",
              help="Healthy time window [s since each log's first sample] (repeatable; "
                   "default: the whole of each log).")
@plant_option
@log_options
@timing_option
@handle_errors
def calibrate(logs, output, windows, plant_path, maps, tz, time_format, command_timing):
    """Fit the plant to logs you declare healthy, so its own model raises no false alarms.

    Fits what the data identify (heat-transfer coefficient, each valve's flow
    gain, inlet temperatures when not logged, the temperature-sensor lag) with
    uncertainties, reports what could not be identified (held at nominal), and
    writes a plant TOML with the calibration's provenance.
    """
    from rcatool.engine.calibrate import calibrate as run
    from rcatool.engine.logs import load_log
    plant_cfg = _load_plant(plant_path)
    mapping = _mapping(maps)
    sources = [load_log(p, plant_cfg, mapping=mapping, tz=tz, time_format=time_format)
               for p in logs]
    wins = [_window(w) for w in windows] or None
    cal = run(sources, plant_cfg, windows=wins, command_timing=command_timing)
    cal.write(output)
    click.echo(cal.summary_text())
    click.echo(f"wrote {output}", err=True)


def main():
    """Console-script entry point."""
    cli(prog_name="rcatool")


if __name__ == "__main__":  # pragma: no cover
    main()
