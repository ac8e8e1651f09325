"""The host's supervision of the device (control.device_supervision): a table
of every transition, then properties of the pure step over any sequence of
reports, findings and answers."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from control.device_supervision import (
    ARM_ACK_TRUST_S,
    RESET_REPORT_S,
    TAKEOVER_RETRY_S,
    Action,
    ArmAcked,
    Authority,
    DisarmRequested,
    HandOver,
    LatchSupervisor,
    ResetAnswered,
    ResetPhase,
    ResetRequested,
    ResumeDevicePhase,
    Seen,
    SendReset,
    SetWalkerArmed,
    Stimulus,
    StopWalker,
    Supervision,
    TakeOver,
    TakeoverAnswered,
    step,
)
from control.device_watch import DeviceView, Finding, Observation
from hal.protocol import DeviceState, Phase

ARMED = DeviceView(alive=True, state=DeviceState.ARMED, phase=Phase.STANCE)
DISARMED = DeviceView(alive=True, state=DeviceState.DISARMED, phase=Phase.STANDBY)
ESTOP = DeviceView(alive=True, state=DeviceState.ESTOP, phase=Phase.STANDBY)
HOLD = DeviceView(alive=True, state=DeviceState.FALLBACK_HOLD, phase=Phase.STANCE)
RAMP = DeviceView(alive=True, state=DeviceState.FALLBACK_RAMP, phase=Phase.SIT_DOWN)
SILENT = DeviceView(alive=False, state=DeviceState.FALLBACK_HOLD, phase=Phase.STANCE)

CONFIRMING = Supervision(reset=ResetPhase.CONFIRMING, reset_acked_s=1.0)
TRUSTED = Supervision(arm_acked_s=1.0)
PENDING = Supervision(takeover_pending=True, last_takeover_s=1.0)
HANDED = Supervision(authority=Authority.HANDED_OVER)
BY_HOST = Supervision(authority=Authority.DISARMED_BY_HOST)


def seen(
    finding: Finding,
    view: DeviceView = HOLD,
    *,
    latched: bool = False,
    standing: bool = True,
    detail: str = "it",
) -> Seen:
    return Seen(Observation(finding, detail), view, latched=latched, standing=standing)


# ------------------------------------------------------------ the table
TABLE: list[tuple[str, Supervision, Stimulus, float, Supervision, tuple[Action, ...]]] = [
    # --- a tick's report: the reset's confirmation, the arm ack's trust
    (
        "reset confirmed by a report that is not ESTOP",
        CONFIRMING,
        DISARMED,
        1.1,
        Supervision(),
        (SetWalkerArmed(False),),
    ),
    (
        "an ESTOP report just after the reset's ack is old news",
        CONFIRMING,
        ESTOP,
        1.0 + RESET_REPORT_S - 0.01,
        CONFIRMING,
        (SetWalkerArmed(False),),
    ),
    (
        "an ESTOP report RESET_REPORT_S after the ack is a new stop",
        CONFIRMING,
        ESTOP,
        1.0 + RESET_REPORT_S + 0.01,
        Supervision(),
        (SetWalkerArmed(False),),
    ),
    (
        "a reset not yet acked is not confirmed by any report",
        Supervision(reset=ResetPhase.SENT),
        DISARMED,
        5.0,
        Supervision(reset=ResetPhase.SENT),
        (SetWalkerArmed(False),),
    ),
    (
        "an arm ack stands in for a DISARMED status that predates it",
        TRUSTED,
        DISARMED,
        1.0 + ARM_ACK_TRUST_S - 0.01,
        TRUSTED,
        (SetWalkerArmed(True),),
    ),
    (
        "an arm ack is not trusted past ARM_ACK_TRUST_S",
        TRUSTED,
        DISARMED,
        1.0 + ARM_ACK_TRUST_S + 0.01,
        Supervision(),
        (SetWalkerArmed(False),),
    ),
    (
        "the device's word ends the arm ack's trust",
        TRUSTED,
        ARMED,
        1.1,
        Supervision(),
        (SetWalkerArmed(True),),
    ),
    (
        "a report other than DISARMED ends the trust at once",
        TRUSTED,
        ESTOP,
        1.1,
        Supervision(),
        (SetWalkerArmed(False),),
    ),
    (
        "armed by the device's word",
        Supervision(),
        ARMED,
        1.0,
        Supervision(),
        (SetWalkerArmed(True),),
    ),
    ("never armed while taking over", PENDING, ARMED, 1.0, PENDING, (SetWalkerArmed(False),)),
    # --- the host's requests and the device's answers
    (
        "a reset of the device's latch is sent and pending",
        TRUSTED,
        ResetRequested(device_in_estop=True),
        2.0,
        Supervision(authority=Authority.DISARMED_BY_HOST, reset=ResetPhase.SENT),
        (SendReset(),),
    ),
    (
        "a reset asked again while the first is confirmed keeps the first ack's time",
        CONFIRMING,
        ResetRequested(device_in_estop=True),
        1.1,
        replace(CONFIRMING, authority=Authority.DISARMED_BY_HOST),
        (SendReset(),),
    ),
    (
        "a reset of the host's latch alone sends nothing",
        TRUSTED,
        ResetRequested(device_in_estop=False),
        2.0,
        BY_HOST,
        (),
    ),
    (
        "a reset keeps a hand-over",
        HANDED,
        ResetRequested(device_in_estop=True),
        2.0,
        replace(HANDED, reset=ResetPhase.SENT),
        (SendReset(),),
    ),
    (
        "a reset's ack starts its confirmation",
        Supervision(reset=ResetPhase.SENT),
        ResetAnswered(ok=True),
        1.0,
        CONFIRMING,
        (),
    ),
    (
        "a reset that failed leaves the device's latch news again",
        Supervision(reset=ResetPhase.SENT),
        ResetAnswered(ok=False),
        1.0,
        Supervision(),
        (),
    ),
    ("an arm ack is trusted from its time", BY_HOST, ArmAcked(), 1.0, TRUSTED, ()),
    ("an arm ack ends a hand-over", HANDED, ArmAcked(), 1.0, TRUSTED, ()),
    ("a disarm is the host's", TRUSTED, DisarmRequested(), 1.0, BY_HOST, ()),
    ("a disarm keeps a hand-over", HANDED, DisarmRequested(), 1.0, HANDED, ()),
    (
        "a take-over acked: the walker resumes from the device's phase",
        PENDING,
        TakeoverAnswered(ok=True),
        1.2,
        replace(PENDING, takeover_pending=False),
        (ResumeDevicePhase("taken over"),),
    ),
    (
        "a take-over refused",
        PENDING,
        TakeoverAnswered(ok=False),
        1.2,
        replace(PENDING, takeover_pending=False),
        (),
    ),
    # --- the watch's findings
    (
        "a fallback's hold is taken over in stance",
        Supervision(),
        seen(Finding.FALLBACK, HOLD, detail="device in FALLBACK_HOLD"),
        3.0,
        Supervision(takeover_pending=True, last_takeover_s=3.0),
        (TakeOver("device in FALLBACK_HOLD after a link loss: taking over", Phase.STANCE),),
    ),
    (
        "a fallback's ramp is taken over as a sit-down",
        Supervision(),
        seen(Finding.FALLBACK, RAMP, detail="device in FALLBACK_RAMP"),
        3.0,
        Supervision(takeover_pending=True, last_takeover_s=3.0),
        (TakeOver("device in FALLBACK_RAMP after a link loss: taking over", Phase.SIT_DOWN),),
    ),
    (
        "a hold reported in standby is taken over in stance",
        Supervision(),
        seen(Finding.FALLBACK, replace(HOLD, phase=Phase.STANDBY)),
        3.0,
        Supervision(takeover_pending=True, last_takeover_s=3.0),
        (TakeOver("it after a link loss: taking over", Phase.STANCE),),
    ),
    (
        "no second take-over while one is pending",
        PENDING,
        seen(Finding.FALLBACK),
        3.0,
        PENDING,
        (),
    ),
    (
        "take-overs are TAKEOVER_RETRY_S apart",
        Supervision(last_takeover_s=3.0),
        seen(Finding.FALLBACK),
        3.0 + TAKEOVER_RETRY_S - 0.01,
        Supervision(last_takeover_s=3.0),
        (),
    ),
    (
        "no take-over while the host's stop is latched",
        Supervision(),
        seen(Finding.FALLBACK, latched=True),
        3.0,
        Supervision(),
        (),
    ),
    (
        "no take-over of a device that does not answer",
        Supervision(),
        seen(Finding.FALLBACK, SILENT),
        3.0,
        Supervision(),
        (),
    ),
    ("no take-over after a hand-over", HANDED, seen(Finding.FALLBACK), 3.0, HANDED, ()),
    (
        "the battery's own sit-down is handed over",
        Supervision(),
        seen(Finding.FALLBACK, replace(HOLD, battery_critical=True)),
        3.0,
        HANDED,
        (HandOver("battery critical: the device sits the patient down itself"),),
    ),
    (
        "handed over once",
        HANDED,
        seen(Finding.FALLBACK, replace(HOLD, battery_critical=True)),
        3.0,
        HANDED,
        (),
    ),
    (
        "a device that disarmed itself: standby, then a take-over",
        Supervision(),
        seen(Finding.DEVICE_DISARMED, DISARMED),
        3.0,
        Supervision(takeover_pending=True, last_takeover_s=3.0),
        (
            StopWalker("the device's fallback sat the patient down"),
            TakeOver("device disarmed itself after a link loss: standby, re-armed", None),
        ),
    ),
    (
        "a device that disarmed itself during a take-over: standby only",
        PENDING,
        seen(Finding.DEVICE_DISARMED, DISARMED),
        3.0,
        PENDING,
        (StopWalker("the device's fallback sat the patient down"),),
    ),
    (
        "a session lost while seated is taken over",
        Supervision(),
        seen(Finding.SESSION_LOST, replace(DISARMED, session_open=False), standing=False),
        3.0,
        Supervision(takeover_pending=True, last_takeover_s=3.0),
        (TakeOver("the link was lost while seated: a new session, re-armed", None),),
    ),
    (
        "a device reset: armed only when asked",
        TRUSTED,
        seen(Finding.DEVICE_RESET, DISARMED),
        3.0,
        replace(TRUSTED, authority=Authority.DISARMED_BY_HOST),
        (),
    ),
    (
        "a device that does not follow a standing patient: its fallback has him",
        Supervision(),
        seen(Finding.UNDER_DELIVERY, ARMED, detail="channel 1: low"),
        3.0,
        HANDED,
        (
            HandOver("channel 1: low: the device does not follow, its fallback sits him down"),
            LatchSupervisor("handed over to the device's fallback"),
        ),
    ),
    (
        "seated, a device that does not follow is the loop's e-stop, not a hand-over",
        Supervision(),
        seen(Finding.UNDER_DELIVERY, ARMED, standing=False),
        3.0,
        Supervision(),
        (),
    ),
]
TABLE += [
    (
        f"{finding.value} is not the supervision's",
        CONFIRMING,
        seen(finding, ARMED),
        1.0,
        CONFIRMING,
        (),
    )
    for finding in (
        Finding.DEVICE_ESTOP,
        Finding.SWING_ENDED,
        Finding.RESEND,
        Finding.OVER_DELIVERY,
    )
]


@pytest.mark.parametrize(
    ("before", "stimulus", "t_s", "after", "actions"),
    [row[1:] for row in TABLE],
    ids=[row[0] for row in TABLE],
)
def test_transition(
    before: Supervision,
    stimulus: Stimulus,
    t_s: float,
    after: Supervision,
    actions: tuple[Action, ...],
) -> None:
    assert step(before, stimulus, t_s) == (after, actions)


def test_a_reset_ack_time_belongs_to_its_confirmation_only() -> None:
    with pytest.raises(ValueError, match="ack time"):
        Supervision(reset=ResetPhase.CONFIRMING)
    with pytest.raises(ValueError, match="ack time"):
        Supervision(reset=ResetPhase.SENT, reset_acked_s=1.0)


def test_the_watch_is_told_what_the_host_expects() -> None:
    assert not Supervision().reset_pending and not Supervision().disarmed_by_host
    assert Supervision(reset=ResetPhase.SENT).reset_pending and CONFIRMING.reset_pending
    assert BY_HOST.disarmed_by_host and HANDED.disarmed_by_host
    assert Supervision().may_command and BY_HOST.may_command
    assert not HANDED.may_command and not PENDING.may_command


# ----------------------------------------------------------- properties
views = st.builds(
    DeviceView,
    alive=st.booleans(),
    state=st.sampled_from([*DeviceState, None]),
    phase=st.sampled_from([*Phase, None]),
    session_open=st.booleans(),
    battery_critical=st.booleans(),
)
observations = st.builds(Observation, st.sampled_from(list(Finding)), st.just("it"))
stimuli: st.SearchStrategy[Stimulus] = st.one_of(
    views,
    views,  # reports are most of what the loop sees
    st.builds(Seen, observations, views, st.booleans(), st.booleans()),
    st.builds(ResetRequested, st.booleans()),
    st.builds(ResetAnswered, st.booleans()),
    st.just(ArmAcked()),
    st.just(DisarmRequested()),
    st.builds(TakeoverAnswered, st.booleans()),
)
gaps_s = st.sampled_from([0.0, 0.02, 0.1, 0.29, 0.3, 0.31, 0.5, 2.0])
histories = st.lists(st.tuples(gaps_s, stimuli), max_size=40)
Step = tuple[Supervision, tuple[Action, ...]]


def run(history: list[tuple[float, Stimulus]]) -> list[tuple[Supervision, Stimulus, float, Step]]:
    """Every step of ``history`` from the initial state: (before, stimulus,
    time, (after, actions))."""
    state, t_s, out = Supervision(), 0.0, []
    for gap_s, stimulus in history:
        t_s = round(t_s + gap_s, 6)
        result = step(state, stimulus, t_s)
        out.append((state, stimulus, t_s, result))
        state = result[0]
    return out


@given(histories)
def test_a_latched_or_handed_over_host_never_takes_the_patient_back(
    history: list[tuple[float, Stimulus]],
) -> None:
    for before, stimulus, _, (_, actions) in run(history):
        latched = isinstance(stimulus, Seen) and stimulus.latched
        if latched or before.handed_over:
            assert not any(isinstance(a, TakeOver) for a in actions)


@given(histories)
def test_a_hand_over_lasts_until_an_arm_is_acked(history: list[tuple[float, Stimulus]]) -> None:
    for before, stimulus, _, (after, _) in run(history):
        if before.handed_over and not after.handed_over:
            assert isinstance(stimulus, ArmAcked)
        if before.handed_over or after.handed_over:
            assert not after.may_command


@given(histories)
def test_a_pending_reset_clears_only_on_the_devices_word(
    history: list[tuple[float, Stimulus]],
) -> None:
    for before, stimulus, t_s, (after, _) in run(history):
        if not before.reset_pending or after.reset_pending:
            continue
        if isinstance(stimulus, ResetAnswered):
            assert not stimulus.ok  # refused: the device is still stopped
            continue
        # Acked, then a report that is not ESTOP, or none for RESET_REPORT_S.
        assert isinstance(stimulus, DeviceView) and before.reset is ResetPhase.CONFIRMING
        assert before.reset_acked_s is not None
        stale = t_s - before.reset_acked_s > RESET_REPORT_S
        assert stimulus.state is not DeviceState.ESTOP or stale


@given(histories)
def test_an_arm_ack_is_trusted_for_arm_ack_trust_s_at_most(
    history: list[tuple[float, Stimulus]],
) -> None:
    for before, stimulus, t_s, (after, actions) in run(history):
        if not isinstance(stimulus, DeviceView):
            continue
        (told,) = actions
        assert isinstance(told, SetWalkerArmed)
        if told.armed and stimulus.state is not DeviceState.ARMED:
            # Only the ack of an Arm, against a DISARMED status, for a while.
            assert after.arm_acked_s is not None and stimulus.state is DeviceState.DISARMED
            assert t_s - after.arm_acked_s <= ARM_ACK_TRUST_S
        if before.takeover_pending:
            assert not told.armed


@given(histories)
def test_one_take_over_at_a_time_and_retried_no_faster_than_takeover_retry_s(
    history: list[tuple[float, Stimulus]],
) -> None:
    last_s: float | None = None
    for before, _, t_s, (after, actions) in run(history):
        took = [a for a in actions if isinstance(a, TakeOver)]
        assert len(took) <= 1
        if took:
            assert not before.takeover_pending and after.takeover_pending
            assert last_s is None or t_s - last_s >= TAKEOVER_RETRY_S
            last_s = t_s


@given(histories)
def test_the_step_is_pure(history: list[tuple[float, Stimulus]]) -> None:
    for before, stimulus, t_s, result in run(history):
        assert step(before, stimulus, t_s) == result
