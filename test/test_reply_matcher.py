"""driver/reply_matcher.py: which request a reply answers, by order, through losses (pure, no I/O)."""

from __future__ import annotations

import pytest

from reach_nnmpc.driver.reply_matcher import ReplyMatcher

P, V, C = 0x03, 0x02, 0x05  # POSITION, VELOCITY, CURRENT, in the order the device answers them
STATE = (P, V, C)
DEVICES = (0x05, 0x04)


def _send(matcher: ReplyMatcher, t: float) -> int:
    return matcher.sent(DEVICES, STATE, 1000.0 + t, t).seq


def test_replies_answer_their_own_requests_even_when_later_ones_were_sent() -> None:
    m = ReplyMatcher(DEVICES)
    first, second = _send(m, 0.0), _send(m, 0.05)
    for device in DEVICES:  # the answers to the first request come after the second request was sent
        assert [m.match(device, pid).seq for pid in STATE] == [first] * 3  # type: ignore[union-attr]
    for device in DEVICES:
        request = m.match(device, P)
        assert request is not None and request.seq == second and request.sent_wall == 1000.05
    assert m.lost == 0


def test_a_lost_reply_does_not_shift_the_ones_after_it() -> None:
    m = ReplyMatcher(DEVICES)
    first, second = _send(m, 0.0), _send(m, 0.05)
    # the first request's replies, device by device as they were asked: V lost from 0x05, P lost from 0x04
    assert [m.match(0x05, pid).seq for pid in (P, C)] == [first, first]  # type: ignore[union-attr]
    assert [m.match(0x04, pid).seq for pid in (V, C)] == [first, first]  # type: ignore[union-attr]
    # the second request's replies are the second request's, not shifted by one
    assert m.match(0x05, P).seq == second  # type: ignore[union-attr]
    assert m.match(0x04, P).seq == second  # type: ignore[union-attr]
    assert m.lost == 2


def test_a_request_one_device_missed_is_given_up_when_another_answers_a_newer_one() -> None:
    m = ReplyMatcher(DEVICES)
    _send(m, 0.0)
    for pid in STATE:
        m.match(0x05, pid)  # 0x04 never saw the first request
    second = _send(m, 0.05)
    assert m.match(0x05, P).seq == second  # type: ignore[union-attr]
    assert m.owed(0x04) == 1  # the first request is no longer waited for
    assert m.match(0x04, P).seq == second  # type: ignore[union-attr]
    assert m.lost == 3


def test_old_requests_are_given_up_and_unknown_replies_are_not_used() -> None:
    m = ReplyMatcher(DEVICES, horizon_s=0.5)
    _send(m, 0.0)
    _send(m, 1.0)  # the first is older than the horizon now
    assert m.owed(0x05) == 1 and m.lost == 6
    assert m.match(0x03, P) is None  # not one of ours
    m.reset()
    assert m.match(0x05, P) is None and m.unmatched == 2


def test_the_quiet_time_that_proves_nothing_more_comes_follows_the_request_spacing() -> None:
    m = ReplyMatcher(DEVICES)
    assert m.max_send_gap() == 0.0
    for t in (0.0, 0.05, 0.25, 0.30):
        _send(m, t)
    assert m.max_send_gap() == pytest.approx(0.20)
    with pytest.raises(ValueError):
        ReplyMatcher(DEVICES, horizon_s=0.0)


def test_the_order_of_the_replies_within_one_request_does_not_matter() -> None:
    m = ReplyMatcher([0x05])
    first = m.sent([0x05], STATE, 1000.0, 0.0).seq
    second = m.sent([0x05], STATE, 1000.05, 0.05).seq
    assert [m.match(0x05, pid).seq for pid in (C, P, V)] == [first] * 3  # type: ignore[union-attr]
    assert [m.match(0x05, pid).seq for pid in (V, C, P)] == [second] * 3  # type: ignore[union-attr]
    assert m.lost == 0
