"""``contact-skills robot ...``: commands about the real robot itself, not a skill.

``robot doctor`` judges whether this machine, under its present load, runs the 1 kHz loop well
enough (:mod:`contact_skills.hardware.doctor`); ``robot calibrate`` measures the pose-dependent bias
of the robot's own wrench estimate (:mod:`contact_skills.franka.wrench_calibration`) for
``--ft robot,calibration=FILE``. Both connect through the one robot-settings parser,
:class:`~contact_skills.cli.common.RobotSettings`; the app (:mod:`contact_skills.cli.app`) adds
this group as ``robot``, and its error handling applies. Heavy modules are imported inside the
commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from contact_skills.cli.common import Json, Realtime, Robot, RobotSettings, Tcp, emit, table

__all__ = ["robot_app"]

robot_app = typer.Typer(name="robot", no_args_is_help=True, rich_markup_mode="markdown",
                        help="The real robot itself: loop health (doctor) and the calibration "
                             "of its wrench estimate (calibrate).")

JointSpeed = Annotated[float, typer.Option(
    "--joint-speed", min=0.01, max=1.0,
    help="Fraction of the joint velocity and acceleration limits the joint moves may use.")]


@robot_app.command()
def doctor(
    robot: Robot,
    ft: Annotated[str, typer.Option(
        "--ft", help="The wrench source the loop polls, as a skill would: "
        "netft:IP[:PORT][,cpf=N,cpt=N] (the F/T socket open and streaming) or "
        "robot[,calibration=FILE].")] = "robot",
    seconds: Annotated[float, typer.Option(
        "--seconds", min=0.1, help="How long to hold the arm in the loop.")] = 10.0,
    tcp: Tcp = "0,0,0",
    realtime: Realtime = True,
    harden: Annotated[bool, typer.Option(
        "--harden/--no-harden", help="Run the loop as a skill does: Python's collector frozen "
        "and off, real-time priority and one CPU where the system allows (default); "
        "--no-harden leaves the host as it is, to compare.")] = True,
    as_json: Json = False,
) -> int:
    """Is this machine fit for 1 kHz control under its present load?

    Holds the arm where it stands, through the loop a skill runs (admittance, command path,
    the wrench source polled every cycle), and reports the loop's timing under the machine's
    present load: host period and response percentiles and histogram, late and lost cycles,
    the robot's command success rate, the F/T stream's rate and gaps, the kernel and real-time
    priority. Says whether the machine is fit for 1 kHz control, by the thresholds in
    contact_skills.robot.loop_timing (with their sources), and whether the host kept up with
    real time (a simulator's clock waits for it; the hold stops after 3 x SECONDS + 2 s of host
    time). Exits 1 when it is not."""
    from contact_skills.hardware.doctor import diagnose

    settings = RobotSettings.parse(robot, ft, tcp, realtime=realtime)

    def progress(held: float, host: float) -> None:
        typer.echo(f"doctor: {held:.1f} of {seconds:g} s held ({host:.1f} s of host time)",
                   err=True)

    with settings.connect(harden_loop=harden) as arm:
        report = diagnose(arm, seconds, require_realtime=realtime, progress=progress)
    out = {"robot": robot, "ft": ft, **report.to_dict()}
    emit(as_json, out, lambda c: _render_doctor(c, out))
    return 0 if report.fit else 1


def _render_doctor(c, out: dict) -> None:
    rows = [[ch["name"], f"{ch['value']:.4g}", f"{ch['limit']:.4g}",
             ("ok" if ch["ok"] else "FAIL") + ("" if ch["required"] else " (not required)"),
             ch["source"]] for ch in out["checks"]]
    c.print(table(f"robot doctor on {out['robot']} ({out['ft']}), {out['seconds']:.1f} s held "
                  f"({out['host_seconds']:.1f} s of host time)",
                  ["check", "value", "limit", "result", "notes"], rows))
    t = out["timing"]
    if "host_period_p50_ms" in t:
        edges = t["histogram_edges_ms"]
        ends = [f"{hi:g}" for hi in edges[1:]] + [""]
        bins = ", ".join(f"{lo:g}-{hi}: {k}"
                         for lo, hi, k in zip(edges, ends, t["histogram"], strict=True) if k)
        lines = [
            f"host period ms: p50 {t['host_period_p50_ms']:.3f}, p99 {t['host_period_p99_ms']:.3f},"
            f" p99.9 {t['host_period_p999_ms']:.3f}, max {t['host_period_max_ms']:.3f}; "
            f"over 1.5 ms {t['late_cycles']:.0f}, over 2 ms {t['host_periods_over_2ms']:.0f}",
            f"host period histogram (ms: cycles): {bins}",
            f"response us: p50 {t.get('response_p50_us', float('nan')):.0f}, "
            f"p99 {t.get('response_p99_us', float('nan')):.0f}, "
            f"max {t.get('response_max_us', float('nan')):.0f}; over 300 us "
            f"{t.get('over_budget_cycles', 0):.0f}, "
            f"over 1 ms {t.get('over_cycle_responses', 0):.0f}",
            f"robot: {t['lost_cycles']:.0f} lost cycles of {t['cycles']:.0f} (longest run "
            f"{t['longest_lost_run']:.0f}), success rate min {t['min_success_rate']:.3f} "
            f"mean {t['mean_success_rate']:.3f}",
        ]
        for line in lines:
            c.print(line, markup=False, highlight=False)
    if (ft := out["ft_stream"]) is not None:
        c.print(f"F/T: {ft['received']:.0f} records, {ft['rate_hz']:.0f} Hz, {ft['lost']:.0f} "
                f"lost, longest wait {ft['longest_wait_ms']:.2f} ms", markup=False,
                highlight=False)
    rt = out["realtime"]
    c.print(f"kernel {rt['kernel']}; load average {out['load_average'][0]:.2f}", markup=False,
            highlight=False)
    h = out["host"]
    c.print(f"the loop's host: collector {h['collector']}; {h['scheduler']}; {h['cpu']}",
            markup=False, highlight=False)
    if out["error"]:
        c.print(f"the robot stopped: {out['error_message']}", markup=False, highlight=False)
    c.print(out["verdict"], markup=False, highlight=False)


@robot_app.command()
def calibrate(
    robot: Robot,
    out: Annotated[Path, typer.Option(
        "--out", help="The calibration file to write (JSON), for --ft robot,calibration=FILE.",
        dir_okay=False)] = Path("wrench-calibration.json"),
    tcp: Tcp = "0,0,0",
    settle: Annotated[float, typer.Option(
        "--settle", min=0.0, help="Seconds at rest in each pose before averaging.")] = 1.0,
    average: Annotated[float, typer.Option(
        "--average", min=0.01, help="Seconds the estimate is averaged in each pose.")] = 1.0,
    joint_speed: JointSpeed = 0.2,
    realtime: Realtime = True,
    as_json: Json = False,
) -> None:
    """Calibrate the pose-dependent bias of the robot's own wrench estimate.

    Moves the unloaded arm (nothing in contact, the tool mounted as it will be used) through a
    few poses within 20 deg of where it stands at the wrist, averages the robot's external-wrench
    estimate at rest in each, and fits its bias as a constant plus the wrench of an unmodelled
    mass at a point of the tool (least squares); writes it to OUT. The arm returns to its start.
    Use it with --ft robot,calibration=OUT and the same --tcp."""
    from contact_skills.franka.wrench_calibration import calibrate_wrench_bias
    from contact_skills.storage.persistence import write_text

    settings = RobotSettings.parse(robot, "robot", tcp, realtime=realtime)
    with settings.connect(joint_speed=joint_speed) as arm:
        run = calibrate_wrench_bias(arm, settle=settle, average=average)
    write_text(out, run.to_json())
    res = run.residuals()
    result = {"robot": robot, "out": str(out), **run.bias.to_dict(),
              "max_residual_force": float(abs(res[:, :3]).max()),
              "max_residual_moment": float(abs(res[:, 3:]).max())}
    b = run.bias

    def render(c) -> None:
        com = "-" if b.com is None else str([round(x, 4) for x in b.com])
        for line in (
            f"{b.poses} poses on {robot}: unmodelled mass {b.mass * 1e3:.1f} g at {com} m "
            f"(TCP frame); offset {[round(x, 3) for x in b.force_offset]} N, "
            f"{[round(x, 4) for x in b.moment_offset]} Nm",
            f"residual RMS {b.residual_rms[0]:.3f} N, {b.residual_rms[1]:.4f} Nm (max "
            f"{result['max_residual_force']:.3f} N); condition {b.condition:.0f}",
            f"written to {out}: use --ft robot,calibration={out} --tcp {tcp}",
        ):
            c.print(line, markup=False, highlight=False)

    emit(as_json, result, render)
