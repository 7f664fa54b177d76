"""What a motion takes from the host and gives back (robot/franka_host.py), in this process: the
collector, the scheduler and the CPU set, each as the system allows."""

from __future__ import annotations

import gc
import os

from contact_skills.franka.host import MotionSection


def test_a_hardened_motion_takes_what_it_reports_and_gives_it_all_back():
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    section = MotionSection()
    with section:
        setup = section.setup
        assert section.active and not gc.isenabled() and gc.get_freeze_count() > 0
        assert setup.collector == "frozen and off"
        fifo = os.sched_getscheduler(0) == os.SCHED_FIFO
        assert fifo == setup.scheduler.startswith("SCHED_FIFO"), setup  # or says it was refused
        assert fifo or "refused" in setup.scheduler
        cpus = os.sched_getaffinity(0)
        assert len(cpus) == 1 and f"CPU {max(before[1])}" in setup.cpu
    assert not section.active and gc.isenabled() and gc.get_freeze_count() == 0
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert section.setup == setup  # what the last motion took, for the doctor


def test_without_hardening_the_host_is_left_as_it_is():
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    section = MotionSection(harden=False)
    with section:
        assert section.active and gc.isenabled() and gc.get_freeze_count() == 0
        assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert section.setup.scheduler == "left as it was"


def test_a_simulator_on_loopback_keeps_the_cpus_and_the_collector_still_stops():
    """A robot on loopback is a simulator on this host: the motion freezes the collector but
    leaves the scheduler and the CPU set, which the simulator's own loop needs."""
    from contact_skills.franka.host import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("172.16.0.2") and not is_loopback("robot.local")
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    section = MotionSection(shared_host=True)
    with section:
        assert not gc.isenabled() and section.setup.collector == "frozen and off"
        assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
        assert "loopback" in section.setup.scheduler and "loopback" in section.setup.cpu
    assert gc.isenabled()
