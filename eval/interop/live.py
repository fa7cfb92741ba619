"""``cenav run --ros2 [DOMAIN]``: a mission's messages published as ROS 2 topics while it runs.

In process the coordinator's agent link is tapped: every node record and delivery goes into a
``MissionStream`` as the agents emit it, and each node's messages are published once the node is complete
(one node later: a heading looks one node ahead), so the topics run with the simulation.  A distributed
run's records reach this process when the run ends; its messages are then published in order of
simulated time.  Either way the messages are those of the MCAP export.  ``--ros2-speed`` paces the
publication at that many simulated seconds per wall-clock second (default: as fast as it runs).
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

from agents.cores.inproc import InProcessLink
from agents.cores.mission import Method, build_mission_cores
from channel.acoustic.factory import make_channel
from channel.coordinator import Coordinator
from channel.messages import AgentOutput, Delivery
from eval.interop.ros2_options import ROUTER_ENDPOINT
from eval.interop.ros_messages import MissionStream, Stamped
from eval.mission import MissionResult, agent_mission, plan_for
from eval.scenario import Scenario


@dataclass
class Pacer:
    """Holds each message back until ``start + time / speed`` on the wall clock (``speed`` 0: never)."""

    publish: Callable[[Stamped], None]
    speed: float = 0.0

    def __post_init__(self) -> None:
        self.start_s = time.monotonic()

    def __call__(self, messages: Sequence[Stamped]) -> None:
        """Publish ``messages`` in order, each at its pace."""
        for m in messages:
            if self.speed > 0:
                delay_s = self.start_s + m.time_ns * 1e-9 / self.speed - time.monotonic()
                if delay_s > 0:
                    time.sleep(delay_s)
            self.publish(m)


@contextlib.contextmanager
def ros2_sink(args: argparse.Namespace) -> Iterator[Callable[[Sequence[Stamped]], None] | None]:
    """The publishing function of ``--ros2`` (``None`` without it), its session closed on exit."""
    if getattr(args, "ros2", None) is None:
        yield None
        return
    from channel.transport.zenoh_config import ZenohOptions, open_session
    from eval.interop import require
    from eval.interop.ros2 import Ros2Publisher

    require(("rosbags",), what="--ros2")
    listen = tuple(args.ros2_listen or ())
    connect = tuple(args.ros2_connect or (() if listen else (ROUTER_ENDPOINT,)))
    session = open_session(ZenohOptions(mode="peer", listen=listen, connect=connect))
    try:
        publisher = Ros2Publisher(session, domain=args.ros2, wait_s=args.ros2_wait)
        try:
            yield Pacer(publisher.publish, args.ros2_speed)
        finally:
            publisher.close()
    finally:
        session.close()


class _TappedLink:
    """An ``InProcessLink`` whose outputs (and the channel's new deliveries) feed a ``MissionStream``."""

    def __init__(
        self, link: InProcessLink, stream: MissionStream, sink: Callable[[Sequence[Stamped]], None]
    ) -> None:
        self.link, self.stream, self.sink = link, stream, sink
        self.coordinator: Coordinator | None = None
        self.seen = 0

    def _take(self, outputs: Sequence[AgentOutput], final: bool = False) -> None:
        log = self.coordinator.deliveries if self.coordinator is not None else []
        self.stream.add([r for o in outputs for r in o.records], log[self.seen :])
        self.seen = len(log)
        self.sink(self.stream.ready(final=final))

    def tick(self, time_s: float, cycle: int) -> dict[str, AgentOutput]:
        """Tick every core; publish what completed."""
        out = self.link.tick(time_s, cycle)
        self._take(list(out.values()))
        return out

    def deliver(self, receiver: str, delivery: Delivery) -> AgentOutput:
        """Hand a delivery to one core; publish what completed."""
        out = self.link.deliver(receiver, delivery)
        self._take([out])
        return out

    def finish(self) -> Mapping[str, AgentOutput]:
        """Finish every core; publish every node left."""
        out = self.link.finish()
        self._take(list(out.values()), final=True)
        return out


def run_inproc_live(
    scenario: Scenario,
    method: Method,
    seed: int,
    sink: Callable[[Sequence[Stamped]], None],
    on_tick: Callable[[float], None] | None = None,
) -> MissionResult:
    """``eval.mission.run_inproc``, with every node's messages handed to ``sink`` as the mission runs.

    ``on_tick(time_s)`` (e.g. a progress bar) hears of every node tick, at simulated time ``time_s``.
    """
    mission = agent_mission(scenario)
    plan = plan_for(mission, method, seed)
    cores = build_mission_cores(mission, method, seed, plan)
    roles = {m.name: "master" for m in scenario.masters} | {s.name: "slave" for s in scenario.slaves}
    link = _TappedLink(InProcessLink(cores), MissionStream(roles), sink)
    coordinator = Coordinator(
        link,
        make_channel(scenario.channel, seed, scenario.environment.sound_speed),
        scenario.mission.steps,
        scenario.mission.dt,
        on_tick,
    )
    link.coordinator = coordinator
    records = coordinator.run()
    return MissionResult(scenario, method.name, seed, records, list(coordinator.deliveries), plan)
