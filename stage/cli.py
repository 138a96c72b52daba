"""``ocfn stage``: drive a real or simulated KDC101, or serve the simulator on a pseudo-terminal.

Sub-commands: ``info``, ``home``, ``move POSITION_MM [--relative]``, ``position``, ``stop``
(all with ``--port URL``) and ``serve-sim --link PATH``.

Exit codes: the project's table in :mod:`exitcodes` (README, "Exit codes"); each stage error
carries its own (``StageError.exit_code``): 2 bad input, 3 target outside the travel (nothing
sent), 4 a bounded wait ran out, 5 connection lost, not opened or port in use, 6 a move ended
away from its target, 7 a controller fault, 130 interrupted (a move in progress stopped first).
"""

from __future__ import annotations

import argparse
import math
import sys

import exitcodes

EXIT_OK, EXIT_ERROR = exitcodes.OK, exitcodes.BAD_INPUT


def _exit_code(exc: Exception) -> int:
    return int(getattr(exc, "exit_code", exitcodes.BAD_INPUT))


def _finite_mm(text: str) -> float:
    """A finite number of mm (NaN and infinities are bad input, not a position)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of mm, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number of mm, got {text!r}")
    return value


def _fmt_position(mm: float) -> str:
    return f"{mm:.6f} mm ({mm * 1000:.3f} µm)"


def _print_status(stage) -> None:
    st = stage.status()
    print(f"position  {_fmt_position(st.position_mm)}")
    print(f"status    0x{st.bits:08X}  {', '.join(st.flags) or '(no flags)'}")


def _with_stage(args: argparse.Namespace, action) -> int:
    from stage.errors import StageError
    from stage.kdc101 import open_stage

    try:
        with open_stage(args.port, actuator=args.actuator) as stage:
            return action(stage) or EXIT_OK
    except StageError as exc:
        print(f"ocfn stage {args.stage_command}: error: {exc}", file=sys.stderr)
        return _exit_code(exc)


def _info(args: argparse.Namespace) -> int:
    def action(stage) -> None:
        info = stage.identify()
        v, a = stage.velocity_params()
        print(f"model     {info.model}")
        print(f"serial    {info.serial}")
        print(f"firmware  {info.firmware}")
        print(f"actuator  {info.actuator}, travel {info.travel_mm[0]:g}–{info.travel_mm[1]:g} mm")
        print(f"profile   {v:.4f} mm/s, {a:.4f} mm/s²")
        _print_status(stage)

    return _with_stage(args, action)


def _home(args: argparse.Namespace) -> int:
    def action(stage) -> None:
        print(f"homing {args.port} ...", flush=True)
        stage.home()
        print("homed")
        _print_status(stage)

    return _with_stage(args, action)


def _move(args: argparse.Namespace) -> int:
    def action(stage) -> None:
        if args.relative:
            reached = stage.move_relative(args.position_mm)
        else:
            reached = stage.move_absolute(args.position_mm)
        kind = "by" if args.relative else "to"
        print(f"moved {kind} {args.position_mm!r} mm; verified at {_fmt_position(reached)}")
        _print_status(stage)

    return _with_stage(args, action)


def _position(args: argparse.Namespace) -> int:
    return _with_stage(args, lambda stage: print(_fmt_position(stage.position())))


def _stop(args: argparse.Namespace) -> int:
    def action(stage) -> None:
        stage.stop(immediate=not args.profiled)
        print("stopped")
        _print_status(stage)

    return _with_stage(args, action)


def _serve_sim(args: argparse.Namespace) -> int:
    from stage.errors import StageError
    from stage.pty_server import serve
    from stage.sim import SimKDC101, SimOptions
    from stage.simlink import FaultConfig, SimLink

    try:
        options = SimOptions(actuator=args.actuator, seed=args.seed, noise_um=args.noise_um,
                             backlash_um=args.backlash_um, time_scale=args.time_scale,
                             start_mm=args.start_mm)
        link = SimLink(SimKDC101(options), FaultConfig(rate=args.fault_rate, seed=args.seed))
        return serve(link, args.link)
    except (StageError, ValueError, OSError) as exc:
        print(f"ocfn stage serve-sim: error: {exc}", file=sys.stderr)
        return EXIT_ERROR


def register(subparsers) -> None:
    """Add ``stage`` and its sub-commands to the ``ocfn`` parser."""
    parser = subparsers.add_parser(
        "stage", help="drive a KDC101 stage controller, or serve the simulated one",
        description="Drive a Thorlabs KDC101 (real or simulated) or serve the simulator on a "
                    "pseudo-terminal.", epilog=exitcodes.help_epilog())
    sub = parser.add_subparsers(dest="stage_command", metavar="ACTION")
    sub.required = True

    actions = {}
    for name, func, text in (
            ("info", _info, "model, serial, firmware, motion profile and status"),
            ("home", _home, "home the stage and wait until homed"),
            ("move", _move, "move to a position (or by a distance) in mm"),
            ("position", _position, "print the position from the position counter"),
            ("stop", _stop, "stop the motor")):
        p = actions[name] = sub.add_parser(name, help=text)
        p.add_argument("--port", required=True,
                       help="serial port path, serial://PATH, sim://[?options] or spy://URL")
        p.add_argument("--actuator", default="Z925", help="actuator profile (default Z925)")
        p.set_defaults(func=func)
    actions["move"].add_argument("position_mm", type=_finite_mm, metavar="POSITION_MM",
                                 help="target position in mm from home (with --relative: the "
                                      "distance, + = forward)")
    actions["move"].add_argument("--relative", action="store_true",
                                 help="move by POSITION_MM instead")
    actions["stop"].add_argument("--profiled", action="store_true",
                                 help="decelerate instead of stopping now")

    p = sub.add_parser("serve-sim", help="serve a simulated KDC101 + PT1-Z9 on a pseudo-terminal")
    p.add_argument("--link", required=True, help="symlink to create, pointing at the pty")
    p.add_argument("--actuator", default="Z925",
                   help="actuator profile to simulate (default Z925)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the position noise and of the link faults (default 0)")
    p.add_argument("--noise-um", type=float, default=0.0,
                   help="standard deviation of the position at rest, µm (default 0)")
    p.add_argument("--backlash-um", type=float, default=0.0,
                   help="backlash between the actuator and the stage, µm (default 0)")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="simulated seconds per real second (default 1: real time)")
    p.add_argument("--start-mm", type=float, default=3.0,
                   help="power-up position, mm from the reverse limit switch (default 3)")
    p.add_argument("--fault-rate", type=float, default=0.0,
                   help="probability that a frame is corrupted, cut or delayed (default 0)")
    p.set_defaults(func=_serve_sim)


__all__ = ["register"]
