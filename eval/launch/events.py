"""Following a distributed run: the coordinator's events, the children's exits, and failing fast.

The coordinator prints one JSON line per event (``listening``, ``joined``, ``ready``, one ``tick`` per node
with its simulated time, ``done``); a reader thread queues them, with ``eof`` when its stdout closes.  ``RunMonitor`` waits for the event a stage needs
while watching the children, and ends the run with one message naming who failed: an agent that ended
before it joined, a coordinator its agents lost (hung or killed), agents that all left, or a stage past
its deadline.
"""

from __future__ import annotations

import contextlib
import json
import queue
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from channel.transport.wire import COORDINATOR
from common.errors import BadInput, RunFailed
from eval.launch.children import Children, describe_status, last_line
from eval.launch.options import DistributedOptions

Event = dict[str, Any]

#: How often the monitor looks at the children while no event comes, seconds.
POLL_S = 0.1
#: Longest wait for the coordinator to exit once its stdout closed before the run started, seconds.
EXIT_WAIT_S = 5.0
#: Beyond the lease, how long a coordinator may outlive the last of its agents before the run fails, seconds.
ORPHAN_GRACE_S = 5.0


class PortTaken(Exception):
    """The coordinator could not listen on the chosen port (someone took it meanwhile)."""


class CoordinatorEvents:
    """The coordinator's event lines, as a queue filled by ``read`` (a reader thread)."""

    def __init__(self) -> None:
        self.queue: queue.Queue[Event] = queue.Queue()

    def read(self, stream: IO[bytes]) -> None:
        """Queue every JSON line of ``stream`` (others are skipped), then ``eof``."""
        with contextlib.suppress(ValueError, OSError):  # the launcher closed the pipe while stopping: the end
            for line in stream:
                with contextlib.suppress(ValueError):
                    self.queue.put(json.loads(line))
        self.queue.put({"event": "eof"})


class RunMonitor:
    """Waits on the coordinator's events while watching every child.

    Args:
        children: The run's processes.
        events: The coordinator's events.
        opts: The launcher's options (lease, stop timeout).
        result_file: Where the coordinator writes its result.
        partial: What the run computed so far, for a ``RunFailed``.
        on_tick: Hears the simulated time of each node tick of the mission, seconds (a progress bar).
    """

    def __init__(
        self,
        children: Children,
        events: CoordinatorEvents,
        opts: DistributedOptions,
        result_file: Path,
        partial: Callable[[], object | None],
        on_tick: Callable[[float], None] | None = None,
    ) -> None:
        self.children, self.events, self.opts = children, events, opts
        self.result_file, self.partial, self.on_tick = result_file, partial, on_tick
        self._joined: set[str] = set()
        self._orphaned_since: float | None = None

    def next_event(self, deadline: float, stage: str) -> Event:
        """The coordinator's next event; raises ``RunFailed`` as soon as the run cannot go on."""
        while True:
            try:
                return self.events.queue.get(timeout=POLL_S)
            except queue.Empty:
                pass
            self.children.note_exits()
            self._check_coordinator_alive(stage)
            if stage == "start-up":
                self.check_starting({})
            self._check_orphaned(stage)
            if time.monotonic() >= deadline:
                raise RunFailed(
                    f"{stage} took longer than its timeout; stopped every process", self.partial()
                )

    def wait_for(self, wanted: str, deadline: float) -> bool:
        """True once the coordinator reports ``wanted``; False if it ended first (with a result)."""
        while True:
            event = self.next_event(deadline, "start-up")
            if event.get("event") == wanted:
                return True
            if event.get("event") == "eof":
                self.coordinator_ended(deadline)
                return False

    def wait_coordinator(self, deadline: float) -> None:
        """Wait for the end of the mission (the coordinator's stdout closes, then it exits), passing on
        each node tick's simulated time to ``on_tick``."""
        while True:
            event = self.next_event(deadline, "the mission")
            if event.get("event") == "eof":
                self.children.wait_exit(COORDINATOR, deadline - time.monotonic())
                return
            time_s = event.get("time_s")
            if event.get("event") == "tick" and self.on_tick is not None and isinstance(time_s, int | float):
                self.on_tick(float(time_s))

    def check_starting(self, event: Event) -> None:
        """Fail at once when an agent process ends before it joined (instead of at the start-up timeout)."""
        if event.get("event") == "joined":
            self._joined.add(str(event.get("name")))
        for name, code in self.children.exited_early.items():
            if name not in self._joined:
                last = last_line(self.children.log(name))
                raise RunFailed(
                    f"agent {name} ended ({describe_status(code)}) before joining the run: {last}"
                )

    def coordinator_ended(self, deadline: float) -> None:
        """The coordinator ended before the run started: say why (``PortTaken``, ``BadInput``, ``RunFailed``).

        Returns only when it left a result (it failed during start-up), for the launcher to report.
        """
        code = self.children.wait_exit(COORDINATOR, min(EXIT_WAIT_S, deadline - time.monotonic()))
        last = last_line(self.children.log(COORDINATOR))
        if code == 2 and "already in use" in last:
            raise PortTaken
        if code == 2:
            raise BadInput(last.removeprefix("cenav: error: ") or "the coordinator rejected its input")
        if self.result_file.exists():
            return
        raise RunFailed(f"the coordinator exited with status {code} before the run started: {last}")

    def _check_coordinator_alive(self, stage: str) -> None:
        """Fail, naming the coordinator, once an agent left because the coordinator's token dropped.

        An agent notices a killed or hung (SIGSTOP) coordinator within the lease; the launcher then
        wakes the coordinator (SIGCONT) and asks it to stop (SIGTERM), so a coordinator that can still
        run writes its partial result before the run fails.
        """
        from agents.process.node import COORDINATOR_LOST_STATUS

        noticed = sorted(n for n, c in self.children.exited_early.items() if c == COORDINATOR_LOST_STATUS)
        coordinator = self.children.procs[COORDINATOR]
        if not noticed or coordinator.poll() is not None:
            return
        self.children.signal(COORDINATOR, signal.SIGCONT)
        self.children.signal(COORDINATOR, signal.SIGTERM)
        self.children.wait_exit(COORDINATOR, self.opts.stop_timeout_s + 3.0)
        raise RunFailed(
            f"the coordinator (pid {coordinator.pid}) stopped answering during {stage}: {noticed[0]} lost its "
            f"liveliness token (coordinator hung or killed; lease {self.opts.lease_s:g} s)",
            self.partial(),
        )

    def _check_orphaned(self, stage: str) -> None:
        """Fail once every agent has left and the coordinator has not ended within the lease and a grace."""
        agents = self.children.agents()
        if agents and all(n in self.children.exited_early for n in agents):
            self._orphaned_since = self._orphaned_since or time.monotonic()
            if time.monotonic() - self._orphaned_since > self.opts.lease_s + ORPHAN_GRACE_S:
                raise RunFailed(f"every agent left and the coordinator did not end ({stage})", self.partial())
