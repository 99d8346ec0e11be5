"""Trial logs written in a second process while the next trial simulates.

`run --mcap` with several trials hands each finished trial to a forked child that writes its
MCAP file (``write_mcap``, the same bytes as in the parent) while the parent simulates the next
trial; only the last trial's write is waited for. The child is forked before the first trial,
so it imports the MCAP writer while trial 0 runs.

The child ignores SIGINT, SIGTERM and SIGHUP: the parent handles them, waits for the writes in
flight (each is a whole trial, under its temporary name) and then keeps them as the run's
incomplete logs. When the parent goes away the child's pipe closes and it ends.

Used only where forking is safe and cheap: on Linux, with no other thread in the process (a
Rerun stream or the viewer runs threads), and for more than one trial; elsewhere the logs are
written in the parent, as before.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import Any

__all__ = ["BackgroundLogWriter"]


class BackgroundLogWriter:
    """A forked child that writes ``write_mcap(path, result, attachments=...)`` on request."""

    def __init__(self) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, self._conn),
                                 name="paci-mujoco-logs", daemon=True)
        self._proc.start()
        child.close()
        self._pending: list[str] = []

    @classmethod
    def start_if_safe(cls) -> BackgroundLogWriter | None:
        """A writer, or None where forking is not safe or not available here."""
        if not sys.platform.startswith("linux") or threading.active_count() != 1:
            return None
        return cls()

    def submit(self, path: str | Path, result: Any, attachments: dict[str, bytes]) -> None:
        """Queue one log; `path` is written whole (atomically) or not at all."""
        self._conn.send((str(path), result, attachments))
        self._pending.append(str(path))

    def wait(self) -> None:
        """Wait for every queued log; raise RuntimeError naming the first that failed."""
        errors = []
        while self._pending:
            path = self._pending[0]
            try:
                status, text = self._conn.recv()
            except EOFError:
                raise RuntimeError(f"the log writer process ended (exit code "
                                   f"{self._proc.exitcode}) before writing {path}") from None
            self._pending.pop(0)
            if status != "ok":
                errors.append(f"{path}: {text}")
        if errors:
            raise RuntimeError("writing a log failed in the log writer process: " + errors[0])

    def close(self) -> None:
        """End the child (after the writes in flight) and reap it."""
        try:
            with contextlib.suppress(OSError):
                self._conn.send(None)  # no more logs
            self._conn.close()
        finally:
            self._proc.join(timeout=60)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()


def _serve(conn, parent_end) -> None:
    parent_end.close()  # the fork copied it: without this, the parent's close is no EOF here
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)  # the parent decides; we finish what we were given
    from paci_mujoco.record.mcap_log import write_mcap

    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return  # the parent closed the pipe or went away
        if job is None:
            return
        path, result, attachments = job
        try:
            write_mcap(path, result, attachments=attachments)
            reply = ("ok", "")
        except BaseException as e:  # noqa: BLE001 - reported to the parent, which raises
            reply = ("error", "".join(traceback.format_exception_only(type(e), e)).strip())
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return
