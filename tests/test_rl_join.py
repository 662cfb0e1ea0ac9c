"""The RL actor's join (actors/rl.py, docs/architecture.md): which sockets it wakes for, and that it answers the
DMA's rl.join for label L from the controllers' outputs for L, whichever came first. Fake sockets, no clock."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from deepnncar.actors.rl import Joins, take_joins, watched
from deepnncar.messages import CvReply, LecReply, RlJoin, RlOutput, RlReply, RlRequest


@dataclass
class Endpoint:
    message: str


@dataclass
class FakeSocket:
    """What `watched` reads of a Subscriber (its endpoint's message type)."""

    message: str

    @property
    def endpoint(self) -> Endpoint:
        return Endpoint(self.message)


@dataclass
class FakeJoin:
    """A Replier on rl.join: queued requests, and what was answered."""

    queued: list[RlJoin] = field(default_factory=list)
    replies: list[Any] = field(default_factory=list)

    def recv(self, _timeout_ms: float | None) -> RlJoin | None:
        return self.queued.pop(0) if self.queued else None

    def reply(self, msg: RlReply) -> bool:
        self.replies.append(msg)
        return True

    def reply_error(self, reason: str) -> None:
        self.replies.append(reason)


class FakeService:
    """RlService's decide: the request's own theta_L as the weight, so the test sees which outputs it got."""

    def decide(self, req: RlRequest) -> RlReply:
        out = RlOutput(w_lec=req.theta_lec / 100.0, w_cv=1.0 - req.theta_lec / 100.0, speed_pwm=15.6)
        return RlReply(
            label=req.label, w_lec=out.w_lec, w_cv=out.w_cv, speed_pwm=out.speed_pwm, t_done=1.0, server_pid=1
        )


CV, LEC, JOIN = FakeSocket("cv_reply"), FakeSocket("lec_reply"), FakeSocket("rl_join")
OUTPUTS = [CV, LEC]


def cv(label: int) -> CvReply:
    return CvReply(label=label, theta_cv=15.0, lane_count=2, segment="straight", stop=False, t_done=1.0)


def lec(label: int, theta: float = 14.0) -> LecReply:
    return LecReply(label=label, theta_lec=theta, t_done=1.0)


def join(label: int) -> RlJoin:
    return RlJoin(label=label, speed_mps=0.3, t_request=1.0)


def test_waiting_for_the_outputs_it_wakes_for_the_one_that_came_last() -> None:
    joins = Joins(give_up_s=10.0)
    joins.pending = join(1)
    assert watched(joins, OUTPUTS, LEC, JOIN) == [LEC]  # the LEC usually answers last: one wake-up a cycle
    joins.add(lec(1))
    assert watched(joins, OUTPUTS, LEC, JOIN) == [CV]  # the LEC's is in: wait for what is missing


def test_outputs_in_before_the_join_wake_it_for_the_join() -> None:
    """At a run's start the DMA's rl.join connection may come up after the controllers' (each connect retries on its
    own): both outputs for L are in, the join for L is not. The actor must wake for the join, not sleep until the
    next cycle's output (or its idle poll) while the DMA waits out its deadline."""
    joins, requests, service = Joins(give_up_s=10.0), FakeJoin(), FakeService()
    joins.add(cv(1))
    joins.add(lec(1, theta=30.0))
    assert not take_joins(requests, joins, service)  # nothing to answer yet
    assert watched(joins, OUTPUTS, LEC, JOIN) == [JOIN]
    requests.queued.append(join(1))
    assert take_joins(requests, joins, service)
    assert [(r.label, r.w_lec) for r in requests.replies] == [(1, 0.3)]  # from label 1's outputs
    assert watched(joins, OUTPUTS, LEC, JOIN) == [LEC]  # answered: back to one wake-up a cycle, none for the join


def test_a_join_is_answered_from_its_own_labels_outputs() -> None:
    joins, requests, service = Joins(give_up_s=10.0), FakeJoin(), FakeService()
    requests.queued.append(join(2))
    joins.add(cv(1))
    joins.add(lec(1, theta=10.0))  # an older label's outputs, kept for a late join
    joins.add(cv(2))
    assert not take_joins(requests, joins, service) and joins.pending is not None
    joins.add(lec(2, theta=20.0))
    assert take_joins(requests, joins, service)
    assert [(r.label, r.w_lec) for r in requests.replies] == [(2, 0.2)]
    assert watched(joins, OUTPUTS, LEC, JOIN) == [LEC]  # label 1's outputs are old: no wake-up for a join for them


def test_a_join_whose_outputs_never_come_is_given_up_when_a_newer_label_answers() -> None:
    joins, requests, service = Joins(give_up_s=10.0), FakeJoin(), FakeService()
    requests.queued.append(join(3))
    joins.add(cv(3))
    assert not take_joins(requests, joins, service)
    joins.add(cv(4))  # the DMA has moved on to label 4: the LEC never answered 3
    assert not take_joins(requests, joins, service)
    assert requests.replies == ["no controller outputs for label 3"] and joins.pending is None


def test_after_a_dma_restart_the_labels_start_again_and_a_late_join_is_still_woken_for() -> None:
    joins, requests, service = Joins(give_up_s=10.0), FakeJoin(), FakeService()
    requests.queued.append(join(500))
    joins.add(cv(500))
    joins.add(lec(500))
    assert take_joins(requests, joins, service)
    requests.queued.append(join(1))  # the restarted DMA's first cycle
    joins.add(cv(1))
    joins.add(lec(1))
    assert take_joins(requests, joins, service)
    joins.add(cv(2))
    joins.add(lec(2))  # label 2's outputs came before its join
    assert watched(joins, OUTPUTS, LEC, JOIN) == [JOIN]
