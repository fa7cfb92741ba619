"""The coordinator: owns simulated time and drives every agent through an ``AgentLink``.

The kernel is SimPy.  Node ticks run at k·Δt (k = 0..N) with URGENT priority, so at equal times every
agent advances before any delivery reaches it; deliveries run at their arrival times in the order the
channel scheduled them; the run closes at t_N after the deliveries due then.  Agents see only the events
the coordinator hands them, so none can act ahead of its grant (conservative synchronisation).

The same coordinator drives cores in-process (``agents.cores.inproc.InProcessLink``) or agent processes over
Zenoh: only the link differs, so both modes give the same trace for the same seed.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Mapping
from operator import attrgetter
from typing import Any, Protocol

import simpy
from simpy.core import NORMAL, URGENT

from channel.acoustic.ideal import Channel
from channel.messages import AgentOutput, Delivery, DeliveryLogEntry, KinematicState, NodeRecord

LATE = NORMAL + 1  # after every ordinary event at the same time


class AgentLink(Protocol):
    """How the coordinator reaches the agents (direct calls, or Zenoh request/reply)."""

    def tick(self, time_s: float, cycle: int) -> Mapping[str, AgentOutput]:
        """Advance every agent to node ``cycle`` at ``time_s``; return each one's output."""
        ...

    def deliver(self, receiver: str, delivery: Delivery) -> AgentOutput:
        """Hand one delivery to ``receiver`` at its arrival time; return what it emits."""
        ...

    def finish(self) -> Mapping[str, AgentOutput]:
        """End the mission; return the agents' last records."""
        ...


class _Scheduled(simpy.events.Event):
    """An already-triggered event at ``delay`` with an explicit priority."""

    def __init__(self, env: simpy.Environment, delay: float, priority: int) -> None:
        super().__init__(env)
        self._ok = True
        self._value = None
        env.schedule(self, priority, delay)  # type: ignore[arg-type]


class Coordinator:
    """Runs one mission of ``steps`` acoustic cycles of ``dt_s`` seconds over ``link`` and ``channel``.

    After ``run`` (or after it raised), ``records``, ``states`` and ``channel.log`` hold what was computed.
    ``on_tick(time_s)`` (a progress report) hears of every node tick once the agents have answered it.
    """

    def __init__(
        self,
        link: AgentLink,
        channel: Channel,
        steps: int,
        dt_s: float,
        on_tick: Callable[[float], None] | None = None,
    ) -> None:
        self.link, self.channel, self.steps, self.dt_s = link, channel, steps, dt_s
        self.on_tick = on_tick
        self.records: list[NodeRecord] = []
        self.states: dict[str, KinematicState] = {}
        self.env = simpy.Environment()
        channel.bind(self.env, self._deliver)

    @property
    def deliveries(self) -> list[DeliveryLogEntry]:
        """The channel's delivery trace so far."""
        return self.channel.log

    def run(self) -> list[NodeRecord]:
        """Run the whole mission and return every agent's trace rows, sorted by (agent, cycle)."""
        clock = self.env.process(self._clock())
        self.env.run(until=clock)
        self.records.sort(key=attrgetter("agent", "cycle"))
        return self.records

    def _clock(self) -> Generator[simpy.events.Event, Any, None]:
        for cycle in range(self.steps + 1):
            delay_s = cycle * self.dt_s - self.env.now
            if cycle > 0:
                yield _Scheduled(self.env, delay_s, URGENT)
            outputs = self.link.tick(cycle * self.dt_s, cycle)
            for name in sorted(outputs):
                self._absorb(name, outputs[name], transmit=False)
            for name in sorted(outputs):
                self._transmit_all(outputs[name])
            if self.on_tick is not None:
                self.on_tick(cycle * self.dt_s)
        yield _Scheduled(self.env, 0.0, LATE)
        final = self.link.finish()
        for name in sorted(final):
            self._absorb(name, final[name], transmit=False)

    def _absorb(self, name: str, output: AgentOutput, transmit: bool) -> None:
        if output.state is not None:
            self.states[name] = output.state
        self.records.extend(output.records)
        if transmit:
            self._transmit_all(output)

    def _transmit_all(self, output: AgentOutput) -> None:
        for tx in output.transmissions:
            self.channel.transmit(tx, self.states)

    def _deliver(self, receiver: str, delivery: Delivery) -> None:
        output = self.link.deliver(receiver, delivery)
        if output.state is not None or output.records or output.transmissions:  # most deliveries emit nothing
            self._absorb(receiver, output, transmit=True)
