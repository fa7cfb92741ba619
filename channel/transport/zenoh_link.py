"""The coordinator's side over Zenoh: its endpoint, ``ZenohLink`` (its ``AgentLink``) and the coordinator main.

Transport: pub/sub with declared publishers (reliable, blocking congestion control) on the run's keys
(``channel.transport.wire``).  The coordinator sends one command per agent and waits for the matching reply, so
the agents see exactly the calls ``agents.cores.inproc.InProcessLink`` makes, in the same order: same seed,
same trace.  Every wait has a deadline; a member whose liveliness token drops (killed, or hung past the
transport lease) or that does not answer in time ends the run with ``RunFailed`` naming it.  The agents'
side is ``channel.transport.agent_endpoint``; what both share is ``channel.transport.endpoint``.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import msgspec

from channel.acoustic.ideal import Channel
from channel.coordinator import Coordinator
from channel.messages import AgentOutput, Delivery, DeliveryLogEntry, NodeRecord
from channel.transport.endpoint import Endpoint, Inbound
from channel.transport.wire import (
    COORDINATOR,
    Body,
    Deliver,
    Envelope,
    Failure,
    Finish,
    Hello,
    HelloAck,
    MissionSpec,
    Output,
    RunKeys,
    Stop,
    Tick,
    WireError,
    session_of,
    split_session,
)
from channel.transport.zenoh_config import ZenohOptions
from common.errors import RunFailed

HELLO_RETRY_S = 0.5


class CoordinatorEndpoint(Endpoint):
    """The coordinator's presence in a run: commands out to every agent, their replies in.

    It learns each agent's nonce from its ``HelloAck`` and accepts a reply only in that agent process's
    session.  It also claims the run id (a liveliness token) and reports a rival coordinator's claim.
    """

    accepts = (HelloAck, Output, Failure)

    def __init__(self, options: ZenohOptions, keys: RunKeys, secret: bytes, agents: Sequence[str]) -> None:
        self._peer_nonce: dict[str, str] = {}  # agent name -> its nonce
        super().__init__(options, keys, secret, COORDINATOR, agents)

    def _inbound_key(self) -> str:
        return self.keys.replies

    def _watched_key(self) -> str:
        return self.keys.alive("*", "*")

    def _outbound_key(self, peer: str) -> str:
        return self.keys.cmd(peer)

    def _declare_role(self, liveliness: Any) -> None:
        """Watch every coordinator's claim on the run id, and claim it."""
        self._entities.append(liveliness.declare_subscriber(self.keys.claims, self._on_claim, history=True))
        self._entities.append(liveliness.declare_token(self.keys.claim(self.nonce)))

    def _sender_of(self, key: str) -> str:
        name = key.rsplit("/", 1)[-1]
        if name not in self._tags:
            raise WireError("unknown-sender", name)
        return name

    def _check_session(self, sender: str, env: Envelope) -> None:
        """A reply must carry this coordinator's nonce and the agent's own nonce."""
        coordinator, agent = split_session(env.session)
        if coordinator != self.nonce:
            raise WireError("session", f"from {sender}: another session of run {self.keys.run_id!r}")
        known = self._peer_nonce.get(sender)
        if isinstance(env.body, HelloAck):
            if not agent:
                raise WireError("session", f"hello answer of {sender} without its nonce")
            if known is None:
                self._peer_nonce[sender] = agent
            elif known != agent:
                raise WireError("session", f"a second process answers as {sender}")
        elif known is None or agent != known:
            raise WireError("session", f"from {sender}: not the session it joined")

    def _on_claim(self, sample: Any) -> None:
        import zenoh

        try:
            session = self.keys.parse_claim(str(sample.key_expr))
            if session is not None and session != self.nonce and sample.kind == zenoh.SampleKind.PUT:
                self.inbox.put(Inbound("rival", COORDINATOR, detail=session))
        except Exception:
            self.rejected.add("malformed")

    def session_for(self, peer: str, body: Body) -> str:
        """This coordinator's nonce, with ``peer``'s nonce once it answered (a hello carries none)."""
        return session_of(self.nonce, "" if isinstance(body, Hello) else self._peer_nonce.get(peer, ""))


class ZenohLink:
    """``AgentLink`` over a ``CoordinatorEndpoint``: one command per agent, then wait for the matching replies."""

    def __init__(self, endpoint: CoordinatorEndpoint, agents: Sequence[str], reply_timeout_s: float, lease_s: float) -> None:
        self.ep, self.agents = endpoint, sorted(agents)
        self.reply_timeout_s, self.lease_s = reply_timeout_s, lease_s
        self.members: dict[str, HelloAck] = {}
        self.agent_rejected: dict[str, dict[str, int]] = {}
        self.cycle = -1
        self._alive: set[str] = set()
        self._on_join: Callable[[str, HelloAck], None] | None = None

    def join(
        self, spec: MissionSpec, timeout_s: float, on_join: Callable[[str, HelloAck], None] | None = None
    ) -> dict[str, HelloAck]:
        """Wait until every agent is up and has accepted ``spec`` (``on_join`` hears of each); return them."""
        self._on_join = on_join
        nonce = self.ep.nonce
        deadline = time.monotonic() + timeout_s
        last_hello: dict[str, float] = {}
        while len(self.members) < len(self.agents):
            now = time.monotonic()
            if now >= deadline:
                missing = ", ".join(a for a in self.agents if a not in self.members)
                raise RunFailed(
                    f"start-up: agent(s) {missing} did not join within {timeout_s:g} s "
                    "(not started, or a different endpoint, run id or token)"
                )
            for name in sorted(self._alive - set(self.members)):
                if now - last_hello.get(name, -1e9) >= HELLO_RETRY_S:
                    self.ep.send(name, Hello(nonce, spec), seq=0)
                    last_hello[name] = now
            item = self.ep.next(min(0.05, deadline - now))
            if item is not None:
                self._on_join_item(item, nonce)
        return dict(self.members)

    def _rival(self, item: Inbound) -> RunFailed:
        return RunFailed(
            f"run id {self.ep.keys.run_id!r} is already in use on this network (another coordinator, session "
            f"{item.detail[:8]}...); give each run its own --run-id"
        )

    def _on_join_item(self, item: Inbound, nonce: str) -> None:
        if item.kind == "rival":
            raise self._rival(item)
        if item.kind == "alive":
            self._alive.add(item.sender)
        elif item.kind == "lost":
            self._alive.discard(item.sender)
            if item.sender in self.members:
                raise RunFailed(f"agent {item.sender} lost during start-up (its liveliness token dropped)")
        elif item.kind == "gap":
            raise RunFailed(f"transport loss during start-up: {item.detail}")
        elif item.envelope is not None and isinstance(item.envelope.body, HelloAck):
            ack = item.envelope.body
            if ack.nonce != nonce or item.sender in self.members:
                return
            if ack.error is not None:
                raise RunFailed(f"agent {item.sender} cannot join: {ack.error}")
            self.members[item.sender] = ack
            if self._on_join is not None:
                self._on_join(item.sender, ack)

    def tick(self, time_s: float, cycle: int) -> dict[str, AgentOutput]:
        """Grant node ``cycle`` at ``time_s`` to every agent; collect every output."""
        self.cycle = cycle
        expected = {name: self.ep.send(name, Tick(time_s, cycle)) for name in self.agents}
        return self._await(expected, f"tick {cycle} (t = {time_s:g} s)")

    def deliver(self, receiver: str, delivery: Delivery) -> AgentOutput:
        """Hand ``delivery`` to ``receiver`` at its simulated arrival time; return its output."""
        seq = self.ep.send(receiver, Deliver(delivery))
        ping = delivery.ping
        what = f"delivery of {ping.sender}'s ping {ping.cycle} at t = {delivery.arrival_time_s:g} s"
        return self._await({receiver: seq}, what)[receiver]

    def finish(self) -> dict[str, AgentOutput]:
        """End the mission; collect the last records."""
        expected = {name: self.ep.send(name, Finish()) for name in self.agents}
        return self._await(expected, "finish")

    def stop(self, reason: str, wait_s: float = 2.0) -> None:
        """Tell every agent to leave, and wait up to ``wait_s`` for their tokens to drop (best effort)."""
        for name in self.agents:
            with contextlib.suppress(Exception):
                self.ep.send(name, Stop(reason))
        deadline = time.monotonic() + wait_s
        while self._alive and time.monotonic() < deadline:
            item = self.ep.next(deadline - time.monotonic())
            if item is not None and item.kind == "lost":
                self._alive.discard(item.sender)
            elif item is not None and item.kind == "alive":
                self._alive.add(item.sender)

    def _await(self, expected: Mapping[str, int], what: str) -> dict[str, AgentOutput]:
        deadline = time.monotonic() + self.reply_timeout_s
        outputs: dict[str, AgentOutput] = {}
        while len(outputs) < len(expected):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                missing = ", ".join(sorted(set(expected) - set(outputs)))
                raise RunFailed(
                    f"agent {missing}: no reply to {what} within {self.reply_timeout_s:g} s (hung agent or "
                    "transport loss)"
                )
            item = self.ep.next(remaining)
            if item is not None:
                self._on_reply(item, expected, outputs, what)
        return outputs

    def _on_reply(
        self, item: Inbound, expected: Mapping[str, int], outputs: dict[str, AgentOutput], what: str
    ) -> None:
        if item.kind == "alive":
            self._alive.add(item.sender)
        if item.kind == "lost":
            self._alive.discard(item.sender)
            raise RunFailed(
                f"agent {item.sender} lost at {what}: its liveliness token dropped (process killed, or hung "
                f"past the {self.lease_s:g} s lease)"
            )
        if item.kind == "gap":
            raise RunFailed(f"transport loss at {what}: {item.detail}")
        if item.kind == "rival":
            raise self._rival(item)
        if item.envelope is None:
            return
        body, sender = item.envelope.body, item.sender
        if isinstance(body, Failure):
            raise RunFailed(f"agent {sender} failed at {what}: {body.message}")
        if isinstance(body, Output) and expected.get(sender) == body.reply_to and sender not in outputs:
            outputs[sender] = body.output
            self.agent_rejected[sender] = body.rejected
        elif not isinstance(body, HelloAck):  # late duplicate hello answers are harmless
            self.ep.rejected.add("unexpected")


# --- the coordinator process ----------------------------------------------------------------------


class ProcessInfo(msgspec.Struct, frozen=True):
    """One process of the run: its role, pid and host."""

    role: str
    pid: int
    host: str


class CoordinatorResult(msgspec.Struct, frozen=True):
    """Everything a coordinator run produced, also when it failed.

    Attributes:
        status: ``ok`` or ``failed``.
        message: Why it failed (empty when ``ok``).
        records: Every trace row received, sorted by (agent, cycle).
        deliveries: The channel's delivery trace so far.
        processes: Name → process info, the coordinator included.
        rejected: Process name → reason → count of messages that process rejected.
        sent: Messages the coordinator sent.
        last_cycle: Last node granted (-1 before the first).
        startup_s: From session open until every agent joined, seconds.
        mission_s: The mission itself (ticks to finish), seconds of wall time.
        coordinator_cpu_s: CPU seconds the coordinator process spent in the mission.
    """

    status: Literal["ok", "failed"]
    message: str
    records: list[NodeRecord]
    deliveries: list[DeliveryLogEntry]
    processes: dict[str, ProcessInfo]
    rejected: dict[str, dict[str, int]]
    sent: int = 0
    last_cycle: int = -1
    startup_s: float = 0.0
    mission_s: float = 0.0
    coordinator_cpu_s: float = 0.0


@dataclass(frozen=True)
class CoordinatorSettings:
    """How the coordinator process runs.

    Attributes:
        options: Its Zenoh endpoints and lease.
        run_id: The run id in every key.
        secret: The run secret (shared with the agents at launch).
        agents: Every agent name.
        reply_timeout_s: Longest wait for one reply, seconds.
        startup_timeout_s: Longest wait for every agent to join, seconds.
    """

    options: ZenohOptions
    run_id: str
    secret: bytes
    agents: tuple[str, ...]
    reply_timeout_s: float = 10.0
    startup_timeout_s: float = 60.0


EventFn = Callable[[str, dict[str, Any]], None]


def run_coordinator(
    settings: CoordinatorSettings, spec: MissionSpec, channel: Channel, on_event: EventFn | None = None
) -> CoordinatorResult:
    """Open the coordinator's endpoint, wait for every agent, run the mission, stop the agents.

    ``on_event(event, data)`` hears of ``listening``, each ``joined`` agent, ``ready`` and, once every agent
    has answered a node tick, ``tick`` with its simulated time ``time_s`` (a launcher's progress bar).

    Raises:
        BadInput: the listen endpoint is in use or bad, a connect endpoint unreachable.
    """
    emit = on_event or (lambda _event, _data: None)
    started = time.monotonic()
    endpoint = CoordinatorEndpoint(settings.options, RunKeys(settings.run_id), settings.secret, settings.agents)
    link = ZenohLink(endpoint, settings.agents, settings.reply_timeout_s, settings.options.lease_s)
    coordinator: Coordinator | None = None
    status: Literal["ok", "failed"] = "ok"
    message, timing, stop_wait_s = "", [0.0, 0.0, 0.0], 2.0
    try:
        emit("listening", {"endpoints": list(settings.options.listen), "pid": os.getpid()})
        link.join(spec, settings.startup_timeout_s, lambda name, ack: emit("joined", {"name": name, "pid": ack.pid}))
        timing[0] = time.monotonic() - started
        emit("ready", {"processes": _processes(link)})
        on_tick = lambda time_s: emit("tick", {"time_s": time_s})  # noqa: E731
        coordinator = Coordinator(link, channel, spec.steps, spec.dt_s, on_tick)
        cpu0, wall0 = time.process_time(), time.monotonic()
        try:
            coordinator.run()
        finally:
            timing[1], timing[2] = time.monotonic() - wall0, time.process_time() - cpu0
    except RunFailed as exc:
        status, message = "failed", str(exc)
    except KeyboardInterrupt:  # a bounded shutdown has begun: leave the agents little time, keep the result
        status, message = "failed", "interrupted (the coordinator was asked to stop)"
        stop_wait_s = 0.5
    except Exception as exc:  # a bug in a channel model or core must still leave a partial result
        traceback.print_exc()
        status, message = "failed", f"the coordinator failed: {type(exc).__name__}: {exc}"
    finally:  # a stop signal that lands during the clean-up must not lose the result
        try:
            link.stop(message or "mission complete", stop_wait_s)
        except KeyboardInterrupt:
            status, message = "failed", message or "interrupted (the coordinator was asked to stop)"
        with contextlib.suppress(KeyboardInterrupt):
            endpoint.close()
    while True:  # the one interrupt a stop signal raises may land here too: build the result again
        try:
            return _result(status, message, coordinator, link, channel, timing)
        except KeyboardInterrupt:
            status, message = "failed", message or "interrupted (the coordinator was asked to stop)"


def _processes(link: ZenohLink) -> dict[str, dict[str, Any]]:
    here = {COORDINATOR: {"role": COORDINATOR, "pid": os.getpid(), "host": socket.gethostname()}}
    return here | {n: {"role": a.role, "pid": a.pid, "host": a.host} for n, a in sorted(link.members.items())}


def _result(
    status: Literal["ok", "failed"],
    message: str,
    coordinator: Coordinator | None,
    link: ZenohLink,
    channel: Channel,
    timing: list[float],
) -> CoordinatorResult:
    records = sorted(coordinator.records if coordinator else [], key=lambda r: (r.agent, r.cycle))
    return CoordinatorResult(
        status=status,
        message=message,
        records=records,
        deliveries=list(getattr(channel, "log", [])),
        processes={n: ProcessInfo(**p) for n, p in _processes(link).items()},
        rejected={COORDINATOR: link.ep.rejected.snapshot()} | dict(sorted(link.agent_rejected.items())),
        sent=link.ep.sent,
        last_cycle=link.cycle,
        startup_s=timing[0],
        mission_s=timing[1],
        coordinator_cpu_s=timing[2],
    )
