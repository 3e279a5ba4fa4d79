"""Status on stderr while flying: a live table per vehicle (rich, on a TTY) or progress lines."""

from __future__ import annotations

import time
from typing import IO, Any

import numpy as np

from groundstation.mavlink.stream import SetpointStream
from groundstation.mavlink.telemetry import VehicleState, battery_text


class StatusView:
    """A live table per vehicle (rich, on a TTY) or a progress line every few seconds."""

    MAX_ROWS = 24

    def __init__(
        self, vehicles: list[VehicleState], stream: SetpointStream, duration_s: float, mode: str, out: IO[str]
    ):
        self.vehicles = vehicles
        self.stream = stream
        self.duration_s = duration_s
        self.out = out
        tty = hasattr(out, "isatty") and out.isatty()
        self.mode = ("live" if tty else "lines") if mode == "auto" else mode
        self._live: Any = None
        self._last = 0.0
        self._console: Any = None
        if self.mode == "live":
            try:
                from rich.console import Console
                from rich.live import Live

                self._console = Console(file=out)
                self._live = Live(self._table(), console=self._console, refresh_per_second=4, transient=False)
                self._live.start()
            except Exception:  # noqa: BLE001 - fall back to plain lines
                self.mode = "lines"

    def say(self, text: str) -> None:
        if self.mode == "off":
            return
        if self._live is not None:
            self._live.console.print(text)
        else:
            print(f"[gs] {text}", file=self.out, flush=True)

    def _rows(self) -> list[tuple[str, ...]]:
        t0 = self.stream.t0
        now = time.monotonic()
        rows: list[tuple[str, ...]] = []
        for v in self.vehicles:
            hb = "-" if v.last_rx is None else f"{now - v.last_rx:.1f}s"
            err = "-"
            if v.position_enu is not None and v.stream == "plan" and t0 is not None:
                sp = self.stream.sampler.sample(now - t0, v.index)[0]
                err = f"{np.linalg.norm(v.position_enu - sp):.2f}"
            elif (
                v.position_enu is not None
                and v.position_ned is not None
                and v.stream == "hold"
                and v.hold_ned is not None
            ):
                err = f"{np.linalg.norm(v.position_ned - v.hold_ned):.2f}"
            rows.append((v.id, hb, v.mode, "armed" if v.armed else "-", err, battery_text(v), "LOST" if v.lost else ""))
        return rows

    def _table(self) -> Any:
        from rich.table import Table

        t = Table(title=self._title(), expand=False)
        for col in ("vehicle", "link age", "mode", "armed", "pos err m", "battery", "note"):
            t.add_column(col)
        rows = self._rows()
        for r in rows[: self.MAX_ROWS]:
            t.add_row(*r)
        if len(rows) > self.MAX_ROWS:
            t.add_row(f"... {len(rows) - self.MAX_ROWS} more", "", "", "", "", "", "")
        return t

    def _title(self) -> str:
        t0 = self.stream.t0
        if t0 is None:
            return "groundstation: preparing"
        return f"groundstation: plan time {time.monotonic() - t0:+.1f} s of {self.duration_s:.1f} s"

    def update(self) -> None:
        now = time.monotonic()
        if self.mode == "live" and self._live is not None:
            if now - self._last >= 0.25:
                self._last = now
                self._live.update(self._table())
        elif self.mode == "lines" and now - self._last >= 2.0:
            self._last = now
            rows = self._rows()
            worst = max((r for r in rows if r[4] != "-"), key=lambda r: float(r[4]), default=None)
            armed = sum(1 for r in rows if r[3] == "armed")
            modes = sorted({r[2] for r in rows})
            line = f"{self._title()}: {armed}/{len(rows)} armed, modes {','.join(modes)}"
            if worst is not None:
                line += f", worst position error {worst[4]} m ({worst[0]})"
            lost = [r[0] for r in rows if r[6]]
            if lost:
                line += f", LOST {','.join(lost)}"
            print(f"[gs] {line}", file=self.out, flush=True)

    def close(self) -> None:
        if self._live is not None:
            try:
                self._live.update(self._table())
                self._live.stop()
            except Exception:  # noqa: BLE001
                pass
            self._live = None
