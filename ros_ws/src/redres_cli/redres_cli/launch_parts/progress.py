"""The progress line of ``redres launch`` on a terminal (stderr a tty, no ``--json``).

One self-overwriting line: simulated time, steps/s and the ETA, from the plant's
``/diagnostics`` (its ``step`` value, ~1 Hz and on state changes), read by the launcher's
probe (:class:`~redres_cli.launch_parts.probe.GraphProbe`) only when the line is redrawn,
so that the probe's executor takes no CPU from the run in between.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import TYPE_CHECKING, Any, TextIO

from redres_core import topics as T
from redres_core.params import NODE_SIM

if TYPE_CHECKING:
    from redres_cli.launch_parts.probe import GraphProbe


class Progress:
    """One self-overwriting progress line on a terminal: simulated time, steps/s, ETA.

    Fed by the plant's ``/diagnostics`` (its ``step`` value, ~1 Hz and on state changes)
    through the launcher's probe; redrawn every :attr:`PERIOD_S` (the ETA counts down in
    between). steps/s is the mean since the start call, so the ETA is steady.
    """

    PERIOD_S = 0.5

    def __init__(self, out: TextIO, dt: float, steps: int) -> None:
        self.out = out
        self.dt = dt
        self.steps = max(int(steps), 1)
        self.t_start: float | None = None
        self.step = 0
        self.t_step: float | None = None
        self.rate = math.nan
        self._next_draw = 0.0
        self._drawn = False
        self._sub: Any = None
        self.received = 0

    def subscribe(self, probe: GraphProbe) -> None:
        """Read the plant's statuses with the probe's node (volatile reader, live only)."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._sub = probe.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS,
                                                   self._on_diagnostics, qos)

    def started(self, now: float) -> None:
        self.t_start = now

    def _on_diagnostics(self, msg: Any) -> None:
        self.received += 1
        for status in msg.status:
            if status.name.lstrip("/") != NODE_SIM:
                continue
            values = {kv.key: kv.value for kv in status.values}
            try:
                step = int(values["step"])
            except (KeyError, ValueError):
                continue
            self.update(step, time.monotonic())

    def update(self, step: int, now: float) -> None:
        """The plant reported ``step`` at wall time ``now`` [s, monotonic]."""
        if step < self.step:
            return
        self.step, self.t_step = step, now
        if self.t_start is not None and now > self.t_start and step > 0:
            self.rate = step / (now - self.t_start)

    def line(self, now: float) -> str:
        """The progress text at wall time ``now``."""
        total = self.steps * self.dt
        text = f"t = {self.step * self.dt:.2f} / {total:.2f} s"
        if math.isfinite(self.rate) and self.rate > 0 and self.t_step is not None:
            eta = max((self.steps - self.step) / self.rate - (now - self.t_step), 0.0)
            text += f"  {self.rate:.0f} steps/s  ETA {eta:.0f} s"
        else:
            text += "  (waiting for the plant's first report)"
        return f"redres launch: {text}"

    def tick(self, probe: GraphProbe, now: float) -> None:
        """Every :attr:`PERIOD_S`: take the statuses that came (a few spins of the probe,
        nothing in between: its executor costs CPU the run needs) and redraw."""
        if now < self._next_draw:
            return
        for _ in range(16):
            before = self.received
            probe.executor.spin_once(timeout_sec=0.0)
            if self.received == before:        # nothing was waiting
                break
        self.draw(time.monotonic())

    def draw(self, now: float) -> None:
        if now < self._next_draw:
            return
        self._next_draw = now + self.PERIOD_S
        with contextlib.suppress(OSError, ValueError):
            self.out.write(f"\r{self.line(now)}\x1b[K")
            self.out.flush()
            self._drawn = True

    def clear(self) -> None:
        """Erase the line (before any other output)."""
        if self._drawn:
            with contextlib.suppress(OSError, ValueError):
                self.out.write("\r\x1b[K")
                self.out.flush()
            self._drawn = False
