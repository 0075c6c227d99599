"""Command-line interface: ``brake-env SUBCOMMAND ...`` (console script, see ``--help``).

Subcommands live in :data:`COMMANDS` (name -> :class:`Command`); more are added with
:func:`register_command`, e.g. from another module imported here.  A subcommand's ``run(args)``
returns the exit code and reports bad input by raising :class:`CliError`, which :func:`main` turns
into ``brake-env: error: <message>`` on stderr and exit code 2 (never a traceback).

Examples::

    brake-env simulate --stimulation 0.2 0.1 0.1 0.6 0.3 0.3
    brake-env simulate --stimulation 0.2 0.1 0.1 0.6 0.3 0.3 --json --plot trial.png
    brake-env params --out params.json      # edit, then: simulate ... --params params.json
    brake-env study --n 10000 --seed 0 --out study     # resumable; then:
    brake-env report study
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import traceback
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

PROG = "brake-env"
EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
TRACEBACK_ENV = "BRAKE_ENV_TRACEBACK"
"""Set this environment variable to get the traceback of an unexpected (internal) error."""


class CliError(Exception):
    """Bad input from the user: reported as ``brake-env: error: <message>``, exit code 2."""


class Command(NamedTuple):
    """One subcommand: ``add_arguments(parser)`` declares its options, ``run(args) -> int``."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


COMMANDS: dict[str, Command] = {}
"""Subcommand registry, in the order shown by ``--help``."""

COMMAND_MODULES = ("agents.commands",)
"""Modules (by name) that register further subcommands: the baseline study, its report and the
demo live with the agents, a layer above brake_env, so this edge imports them by name when the
parser is built instead of brake_env importing upwards."""


def register_command(name: str, help: str, add_arguments: Callable[[argparse.ArgumentParser], None],
                     run: Callable[[argparse.Namespace], int]) -> None:
    """Add (or replace) the subcommand ``name``."""
    COMMANDS[name] = Command(help, add_arguments, run)


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`CliError` instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise CliError(f"{message} (see '{self.prog} --help')")


# ---------------------------------------------------------------------------------------------
# Shared argument helpers (for this and future subcommands)
# ---------------------------------------------------------------------------------------------


def parse_stimulation(values: Sequence[str]) -> list[float]:
    """Six numbers in [0, 1] from the command line; :class:`CliError` naming what is wrong."""
    from brake_env.params import MUSCLE_NAMES

    order = ", ".join(MUSCLE_NAMES)
    if len(values) != len(MUSCLE_NAMES):
        raise CliError(f"--stimulation needs {len(MUSCLE_NAMES)} values ({order}), "
                       f"got {len(values)}")
    out = []
    for name, text in zip(MUSCLE_NAMES, values, strict=True):
        try:
            v = float(text)
        except ValueError:
            raise CliError(f"--stimulation value {text!r} ({name}) is not a number") from None
        if not math.isfinite(v):
            raise CliError(f"--stimulation value {text!r} ({name}) is not a finite number")
        if not 0.0 <= v <= 1.0:
            raise CliError(f"--stimulation value {text} ({name}) is outside [0, 1]")
        out.append(v)
    return out


def load_params_file(path: str | None) -> Any:
    """The :class:`~brake_env.params.ModelParams` of a JSON file (default parameters for None)."""
    from brake_env.params import ModelParams

    if path is None:
        return ModelParams()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CliError(f"cannot read params file {path}: {error_reason(exc)}") from None
    try:
        return ModelParams.from_json(text)
    except json.JSONDecodeError as exc:
        raise CliError(f"params file {path} is not valid JSON: {exc}") from None
    except (ValueError, TypeError, KeyError) as exc:
        raise CliError(f"bad params file {path}: {exc}") from None


def load_pulse_file(path: str | None, units: str | None = None, check: bool = True) -> Any:
    """The crash pulse of a CSV/EV5 file (the default half-sine for None); ``units`` of a CSV's
    acceleration (default g); ``check``: refuse an implausible delta-v or duration; warnings
    (e.g. an unexpected delta-v) go to stderr as ``brake-env: warning: ...``."""
    from brake_env.pulse_files import PulseFileError, load_pulse

    suffix = Path(path).suffix.lower() if path is not None else None
    if units is not None and path is None:
        raise CliError("--pulse-units needs --pulse FILE.csv (the default half-sine has no file)")
    if units is not None and suffix == ".ev5":
        raise CliError("--pulse-units applies to a CSV pulse only; an EV5 download states its "
                       "own units")
    if path is None:
        return None
    kwargs: dict[str, Any] = {"check_plausible": check}
    if suffix == ".csv":
        kwargs["units"] = units or "g"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            pulse = load_pulse(path, **kwargs)
        except PulseFileError as exc:
            raise CliError(f"bad pulse file: {exc}") from None
        except (ValueError, OSError) as exc:
            raise CliError(f"bad pulse file {path}: {error_reason(exc)}") from None
    for w in caught:
        print(f"{PROG}: warning: {w.message}", file=sys.stderr)
    return pulse


def check_output_path(path: str, what: str, suffixes: Sequence[str] | None = None) -> Path:
    """Fail early (before a long computation) if ``path`` cannot be written."""
    p = Path(path)
    if suffixes is not None and p.suffix.lower().lstrip(".") not in suffixes:
        raise CliError(f"{what} {path}: unsupported file type {p.suffix or '(none)'!r}; use one "
                       f"of {', '.join('.' + s for s in suffixes)}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise CliError(f"{what} {path}: directory {parent} does not exist")
    if p.is_dir():
        raise CliError(f"{what} {path} is a directory")
    return p


def error_reason(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return str(exc)


def _plot_formats() -> list[str]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return sorted(FigureCanvasAgg(Figure()).get_supported_filetypes())


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def dumps_json(obj: Any) -> str:
    """Strict JSON (no NaN/Infinity: non-finite floats become null)."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(obj), default=_json_default, allow_nan=False, indent=2)


# ---------------------------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------------------------

PEAK_ROWS = (
    ("F_RF", "rearfoot force F_RF"),
    ("F_AT", "Achilles tendon force F_AT"),
    ("F_CF", "calcaneal force F_CF"),
    ("F_AJ", "ankle joint force F_AJ"),
)


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """The options that choose the model and the crash: ``--pulse``, ``--pulse-units`` and
    ``--params`` (read them with :func:`load_pulse_file` and :func:`load_params_file`)."""
    p.add_argument("--pulse", metavar="FILE",
                   help="crash pulse: CSV of time (s), acceleration, or an NHTSA EV5 header "
                        "(default: 61.5 km/h, 100 ms half-sine)")
    p.add_argument("--pulse-units", choices=("g", "m/s^2"),
                   help="acceleration units of a CSV pulse (default: g)")
    p.add_argument("--no-pulse-check", action="store_true",
                   help="load a pulse file whose delta-v (1-40 m/s) or duration (2 s) no "
                        "frontal crash has")
    p.add_argument("--params", metavar="PARAMS.json",
                   help="model parameters (as written by 'brake-env params --out')")


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: a whole number >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text} is less than {minimum}")
        return value

    return parse


def _add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    from brake_env.params import MUSCLE_NAMES

    p.add_argument("--stimulation", "-u", nargs="+", required=True, metavar="U",
                   help="six target stimulations in [0, 1], in the order "
                        + ", ".join(MUSCLE_NAMES))
    add_model_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (the result plus params_hash) and nothing else")
    p.add_argument("--plot", metavar="FILE.png",
                   help="write the trial figure (posture in the cabin, crash time series)")


def _run_simulate(args: argparse.Namespace) -> int:
    stimulation = parse_stimulation(args.stimulation)
    params = load_params_file(args.params)
    plot_path = None
    if args.plot:
        plot_path = check_output_path(args.plot, "plot file", _plot_formats())
    pulse = load_pulse_file(args.pulse, args.pulse_units, not args.no_pulse_check)

    from brake_env.simulator.trial import pulse_key, simulate_trial

    try:
        result = simulate_trial(stimulation, params=params, pulse=pulse,
                                record=plot_path is not None)
    except (ValueError, TypeError, RuntimeError) as exc:
        # Stimulation is validated above, so this comes from the parameter set or the pulse
        # (RuntimeError: the relaxed seated phase of this parameter set cannot be integrated).
        raise CliError(f"cannot simulate with these parameters/pulse: {exc}") from None

    if plot_path is not None:
        from brake_env.plotting import trial_figure

        fig = trial_figure(result, params)
        try:
            fig.savefig(plot_path, dpi=120)
        except OSError as exc:
            raise CliError(f"cannot write plot file {plot_path}: {error_reason(exc)}") from None

    if args.json:
        out = result.to_json_dict()
        out["params_hash"] = params.hash
        if pulse is not None:
            out["pulse"] = {"name": pulse.name, "key": pulse_key(pulse)}
        print(dumps_json(out))
    else:
        print(format_result(result, params, pulse))
        if plot_path is not None:
            print(f"\nwrote {plot_path}")
    return EXIT_OK


def format_result(result: Any, params: Any, pulse: Any = None) -> str:
    """Readable table of a :class:`~brake_env.simulator.trial.TrialResult`."""
    from brake_env.params import MUSCLE_NAMES

    pr = params.protocol
    lines = [f"params {params.hash}   pulse "
             + ("default half-sine (61.5 km/h, 100 ms)" if pulse is None else
                f"{pulse.name} (delta-v {pulse.delta_v * 3.6:.1f} km/h, "
                f"{pulse.duration * 1e3:.0f} ms)")]
    lines.append("stimulation  " + "  ".join(
        f"{name} {u:.3f}" for name, u in zip(MUSCLE_NAMES, result.stimulation, strict=True)))
    lines.append("")

    pre = result.pre_impact
    lines.append(f"Pre-impact (t = {pr.impact_time:g} s)")

    def row(label: str, value: Any, fmt: str, unit: str, note: str = "") -> str:
        text = "n/a" if value is None or not math.isfinite(value) else format(value, fmt)
        return f"  {label:<28}{text:>10} {unit:<4}{('  ' + note) if note else ''}".rstrip()

    if "pedal_force" in pre:
        lines += [
            row("brake pedal force BF", pre["pedal_force"], ".1f", "N"),
            row("heel distance HD", pre["heel_distance"], ".4f", "m"),
            row("hip angle", pre["hip_angle"], ".1f", "deg", "(flexion +)"),
            row("knee angle KA", pre["knee_angle"], ".1f", "deg", "(flexion -)"),
            row("ankle angle", pre["ankle_angle"], ".1f", "deg", "(plantarflexion -)"),
            row("HAT COM height", pre["hat_com_height"], ".4f", "m", "(above seat bight)"),
            row("Achilles tendon force F_AT", pre["achilles_force"], ".1f", "N"),
            row("hip above the seat pan", pre["hip_seat_height"], ".4f", "m"),
            row("kinetic energy", pre["kinetic_energy"], ".3f", "J",
                "(body, relative to the vehicle; 0 at rest)"),
        ]
    reasons = {
        "pedal_force": f"BF outside [0, {pr.max_pedal_force:g}] N",
        "heel_distance": f"HD outside [0, {pr.max_heel_distance:g}] m",
        "hat_com_height": f"HAT COM not below {pr.max_hat_com_height:g} m",
        "unstable": "braking phase unstable",
    }
    rejected = pre.get("rejection_reasons", ())
    verdict = "yes" if pre.get("accepted") else (
        "no: " + "; ".join(reasons.get(r, r) for r in rejected))
    lines.append(f"  {'accepted':<28}{verdict}")
    lines.append("")

    peaks = result.peaks
    lines.append("Crash peaks (time after impact)")
    if peaks:
        for name, label in PEAK_ROWS:
            t = peaks.get(f"t_{name}", math.nan)
            value = peaks.get(name, math.nan)
            # A force that stays zero has no peak, so no time (the report's rule too).
            when = "never loaded" if value == 0.0 else f"at {t * 1e3:6.1f} ms"
            lines.append(row(label, value, ".1f", "N", when))
        t = peaks.get("t_peak_dorsiflexion", math.nan)
        lines.append(row("peak ankle dorsiflexion", peaks.get("peak_dorsiflexion", math.nan),
                         ".1f", "deg", f"at {t * 1e3:6.1f} ms"))
    else:
        lines.append("  (no crash results)")
    lines.append("")
    lines.append(f"status: {'UNSTABLE: ' if result.unstable else ''}{result.status}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# params
# ---------------------------------------------------------------------------------------------


def _add_params_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="FILE",
                   help="write the JSON to FILE (default: print it on stdout, hash on stderr)")
    p.add_argument("--params", metavar="PARAMS.json",
                   help="validate and normalise this parameter file instead of the defaults")


def _run_params(args: argparse.Namespace) -> int:
    params = load_params_file(args.params)
    text = params.to_json() + "\n"
    if args.out:
        path = check_output_path(args.out, "params file")
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise CliError(f"cannot write params file {path}: {error_reason(exc)}") from None
        print(f"wrote {path} (params hash {params.hash})")
    else:
        sys.stdout.write(text)
        print(f"params hash {params.hash}", file=sys.stderr)
    return EXIT_OK


register_command("simulate", "simulate one braking trial and the crash", _add_simulate_arguments,
                 _run_simulate)
register_command("params", "print or write the model parameters as JSON (with their hash)",
                 _add_params_arguments, _run_params)


# ---------------------------------------------------------------------------------------------
# entry point
# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from brake_env import __version__

    for module in COMMAND_MODULES:
        importlib.import_module(module)

    parser = _Parser(prog=PROG, description="Braking driver in a frontal car crash "
                     "(Hardin, Su & van den Bogert 2004).")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 2 bad input, 1 internal error)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        return int(args._run(args))
    except CliError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # last resort: a message, not a traceback
        if os.environ.get(TRACEBACK_ENV):
            traceback.print_exc()
        print(f"{PROG}: error: internal error: {type(exc).__name__}: {exc} "
              f"(set {TRACEBACK_ENV}=1 for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    # ``python -m brake_env.cli`` executes this file as ``__main__``. Calling main() of the
    # imported module ``brake_env.cli`` instead (executed to the end on import, and the one the
    # ``brake-env`` console script and other modules' register_command() calls use) makes every
    # command count, wherever it is registered and wherever this guard stands.
    from brake_env.cli import main as _main

    sys.exit(_main())
