"""ftc_sim's start handshake (ftc_sim.start), on its own: no ROS, the wall clock given."""

from __future__ import annotations

from ftc_sim.start import Action, FirstStateAck, Phase, StartHandshake

MISSING = ["the controller's answer to state 0"]


def test_lockstep_step_0_goes_out_once_every_participant_stayed_matched_for_the_settle_time():
    s = StartHandshake(settle_s=0.2, reoffer_s=0.1)
    assert not s.lockstep(0.0, MISSING) and s.phase is Phase.WAITING
    assert not s.lockstep(0.1, []) and s.phase is Phase.SETTLING
    assert not s.lockstep(0.25, MISSING) and s.phase is Phase.WAITING   # lost one: again
    assert not s.lockstep(0.3, [])
    assert not s.lockstep(0.45, [])                                     # 0.15 s settled
    assert s.lockstep(0.5, []) and s.running and s.since == 0.5
    assert not s.lockstep(0.6, [])                                      # only once


def test_realtime_state_0_is_offered_again_until_answered_then_the_clock_starts():
    s = StartHandshake(settle_s=0.2, reoffer_s=0.1)
    assert s.offer(10.0) and not s.offer(10.01)                 # the first offer only
    assert s.realtime(10.05, MISSING, timeout=5.0) is Action.WAIT
    assert s.realtime(10.11, MISSING, timeout=5.0) is Action.REOFFER
    assert s.realtime(10.16, MISSING, timeout=5.0) is Action.WAIT
    assert s.realtime(10.3, [], timeout=5.0) is Action.START
    assert s.running and s.offered == 10.0


def test_realtime_start_goes_without_what_is_missing_after_the_timeout():
    s = StartHandshake(settle_s=0.2, reoffer_s=0.1)
    s.offer(0.0)
    assert s.realtime(0.49, MISSING, timeout=0.5) in (Action.WAIT, Action.REOFFER)
    assert s.realtime(0.5, MISSING, timeout=0.5) is Action.START_WITHOUT and s.running


def test_state_0_acknowledged_or_given_up_on_after_the_timeout():
    ack = FirstStateAck(timeout_s=5.0)
    assert not ack.check(False, now=104.0, since=100.0)
    assert ack.check(True, now=104.5, since=100.0) and not ack.gave_up
    late = FirstStateAck(timeout_s=5.0)
    assert late.check(False, now=105.1, since=100.0) and late.gave_up
    assert late.check(False, now=200.0, since=100.0)             # stays given up on
