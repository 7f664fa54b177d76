"""Ctrl-C as a request: the first SIGINT is remembered and passed on, the program raises it
where it chooses, a second one raises at once, and the old handler comes back."""

from __future__ import annotations

import os
import signal

import pytest

from contact_skills.core.interruption import InterruptedAtRest, Interruption


def test_the_first_ctrl_c_is_a_request_the_second_an_interrupt():
    before = signal.getsignal(signal.SIGINT)
    calls = []
    with Interruption(lambda: calls.append("stop")) as interruption:
        interruption.check()  # nothing pressed: goes on
        os.kill(os.getpid(), signal.SIGINT)
        assert interruption.requested and calls == ["stop"]  # no exception where it landed
        with pytest.raises(InterruptedAtRest):
            interruption.check()
        with pytest.raises(KeyboardInterrupt) as second:
            os.kill(os.getpid(), signal.SIGINT)
        assert not isinstance(second.value, InterruptedAtRest)
    assert signal.getsignal(signal.SIGINT) is before
    assert issubclass(InterruptedAtRest, KeyboardInterrupt)  # uncaught, it stops as Ctrl-C does


def test_a_second_ctrl_c_is_left_to_on_repeat_while_it_takes_it_over():
    """A motion runs (``on_repeat`` says True): the second Ctrl-C raises nothing where it
    lands; the arm at rest (False): it raises at once."""
    moving = [True]
    repeats = []

    def on_repeat() -> bool:
        repeats.append(moving[0])
        return moving[0]

    with Interruption(lambda: None, on_repeat) as interruption:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)  # in motion: taken over, no exception here
        assert interruption.requested and repeats == [True]
        moving[0] = False
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert repeats == [True, False]
