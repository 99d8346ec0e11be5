"""Trial logs written in a second process while the next trial simulates.

`run --mcap` with several trials hands each finished trial to a forked child that writes its
MCAP file (``write_mcap``, the same bytes as in the parent) while the parent simulates the next
trial; only the last trial's write is waited for. The child is forked before the first trial,
so it imports the MCAP writer while trial 0 runs.

The writer is an optimisation, never a second way to lose a log:
- the parent keeps every result until the child has said it is written; the replies are read
  as they come (each `submit` first collects those already there), so the pipe never fills;
- if the child dies (killed, out of memory), the parent writes the unacknowledged logs itself;
- a failed write (a full disk) is raised at the next `submit` or at `wait`, naming the log;
- the child ignores SIGINT, SIGTERM and SIGHUP: the parent handles them, lets the writes in
  flight finish (`finish`), and keeps them as the run's incomplete logs; the child ends when
  its pipe closes or its parent is gone.

Used only where forking is safe and cheap: on Linux, in a process that may have children (not
a daemonic `multiprocessing` worker), with no other thread running (a Rerun stream or the
viewer runs threads), and for more than one trial; elsewhere the logs are written in the
parent, as before.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["BackgroundLogWriter", "LogWriteError"]


class LogWriteError(OSError):
    """A log could not be written (the child's error, as one line)."""


class BackgroundLogWriter:
    """A forked child that writes ``write_mcap(path, result, attachments=...)`` on request.

    `write_here(path, result, attachments)` is what the parent calls for a log the child could
    not take (it died); `name_of(path)` turns a temporary path into the name a message gives.
    """

    def __init__(self, write_here: Callable[[Path, Any, dict], object],
                 name_of: Callable[[str], str] = str) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, self._conn, os.getpid()),
                                 name="paci-mujoco-logs", daemon=True)
        self._proc.start()
        child.close()
        self._write_here = write_here
        self._name_of = name_of
        self._pending: list[tuple[str, Any, dict]] = []  # sent, not yet acknowledged, in order
        self._dead = False

    @classmethod
    def start_if_safe(cls, write_here: Callable[[Path, Any, dict], object],
                      name_of: Callable[[str], str] = str) -> BackgroundLogWriter | None:
        """A writer, or None where forking is not safe or not allowed here."""
        if (not sys.platform.startswith("linux") or threading.active_count() != 1
                or multiprocessing.current_process().daemon):
            return None
        return cls(write_here, name_of)

    def submit(self, path: str | Path, result: Any, attachments: dict[str, bytes]) -> None:
        """Queue one log (written whole, atomically, or not at all); first collect the replies
        already there, raising the first failed write."""
        self._collect(block=False)
        job = (str(path), result, attachments)
        self._pending.append(job)
        if self._dead:
            self._take_over()
            return
        try:
            self._conn.send(job)
        except OSError:  # the child is gone (BrokenPipeError and the like)
            self._dead = True
            self._take_over()

    def wait(self) -> None:
        """Wait until every queued log is written; raise LogWriteError for a failed one."""
        self._collect(block=True)

    def finish(self) -> None:
        """`wait`, then end the child; for the cleanup after an error or a signal (the caller
        defers further signals): what was queued is on disk afterwards."""
        try:
            self._collect(block=True)
        finally:
            self.close()

    def close(self) -> None:
        """End the child (after the writes it was given) and reap it."""
        with contextlib.suppress(OSError):
            self._conn.send(None)  # no more logs
        with contextlib.suppress(OSError):
            self._conn.close()
        self._proc.join(timeout=60)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()

    def _collect(self, *, block: bool) -> None:
        while self._pending and not self._dead:
            try:
                if not block and not self._conn.poll():
                    return
                status, text = self._conn.recv()
            except (EOFError, OSError):  # the child died: write what it did not confirm
                self._dead = True
                break
            path, _, _ = self._pending.pop(0)
            if status != "ok":
                raise LogWriteError(f"writing {self._name_of(path)} failed: {text}")
        if self._dead:
            self._take_over()

    def _take_over(self) -> None:
        while self._pending:
            path, result, attachments = self._pending[0]
            self._write_here(Path(path), result, attachments)
            self._pending.pop(0)


def _serve(conn, parent_end, parent_pid: int) -> None:
    parent_end.close()  # the fork copied it: without this, the parent's close is no EOF here
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)  # the parent decides; we finish what we were given
    from paci_mujoco.record.mcap_log import write_mcap

    while True:
        try:
            while not conn.poll(1.0):
                if os.getppid() != parent_pid:
                    return  # the parent is gone (killed): nobody waits for these logs
            job = conn.recv()
        except (EOFError, OSError):
            return  # the parent closed the pipe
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
        except OSError:
            return
