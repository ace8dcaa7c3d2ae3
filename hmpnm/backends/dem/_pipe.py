"""A long-lived worker process spoken to over its stdin/stdout pipes (never a socket).

Every exchange has a timeout (selectors on the pipes; stdin written
non-blocking).  The worker's stderr is drained continuously into a ring
buffer, so it can never fill the pipe and deadlock the worker, and its tail
is attached to every error.  A worker that dies or times out is killed (it is
our own child) and :class:`WorkerError` is raised; a Python exception inside
the worker comes back as :class:`WorkerRequestError` and the worker lives on.
"""

from __future__ import annotations

import collections
import os
import selectors
import subprocess
import time

from ...errors import BackendError
from . import _frames


class WorkerError(BackendError):
    """The worker process died, hung or broke the framing."""


class WorkerTimeout(WorkerError):
    """An exchange with the worker ran past its timeout."""


class WorkerRequestError(BackendError):
    """The worker is alive but the request failed inside it."""


class PipeWorker:
    """Generic framed-pipe worker process (used for YADE and LIGGGHTS)."""

    def __init__(
        self,
        argv: list[str],
        env: dict | None = None,
        start_timeout: float = 60.0,
        stderr_lines: int = 60,
        cwd: str | None = None,
    ) -> None:
        self.argv = argv
        self._tail = collections.deque(maxlen=stderr_lines)
        self._errbuf = b""
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            cwd=cwd,
            bufsize=0,
            close_fds=True,
            start_new_session=True,
        )
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            os.set_blocking(f.fileno(), False)
        self._rbuf = bytearray()
        self._id = 0
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.proc.stdout, selectors.EVENT_READ, "out")
        self.sel.register(self.proc.stderr, selectors.EVENT_READ, "err")
        self.ready = self._read_frame(start_timeout, what="startup")[0]

    # ---------------------------------------------------------------- utils
    def stderr_tail(self):
        self._drain_err()
        t = list(self._tail)
        if self._errbuf:
            t.append(self._errbuf.decode("utf-8", "replace"))
        return "\n".join(t)

    def _drain_err(self):
        try:
            while True:
                b = os.read(self.proc.stderr.fileno(), 65536)
                if not b:
                    break
                self._on_err(b)
        except (BlockingIOError, OSError, ValueError):
            pass

    def _on_err(self, b):
        self._errbuf += b
        *lines, self._errbuf = self._errbuf.split(b"\n")
        for ln in lines:
            self._tail.append(ln.decode("utf-8", "replace"))

    def _fail(self, exc_cls, msg):
        self.kill()
        raise exc_cls(f"{msg}\n--- worker stderr tail ---\n{self.stderr_tail()}")

    def kill(self):
        if self.proc.poll() is None:
            try:
                self.proc.kill()  # our own child, by pid
            except OSError:
                pass
        try:
            self.proc.wait(5)
        except Exception:
            pass
        self._drain_err()

    # ------------------------------------------------------------ transport
    def _write_all(self, data, deadline):
        fd = self.proc.stdin.fileno()
        view = memoryview(data)
        wsel = selectors.DefaultSelector()
        wsel.register(fd, selectors.EVENT_WRITE)
        try:
            while view:
                if self.proc.poll() is not None:
                    self._fail(
                        WorkerError, f"worker exited (rc={self.proc.returncode}) while sending"
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    self._fail(WorkerTimeout, "timeout while sending request")
                # keep draining stderr while we wait to write
                for key, _ in self.sel.select(0):
                    if key.data == "err":
                        self._drain_err()
                if wsel.select(min(left, 0.2)):
                    try:
                        n = os.write(fd, view)
                        view = view[n:]
                    except BlockingIOError:
                        pass
                    except BrokenPipeError:
                        self.proc.wait(5) if self.proc.poll() is None else None
                        self._fail(
                            WorkerError, f"worker closed its stdin (rc={self.proc.returncode})"
                        )
        finally:
            wsel.close()

    def _read_frame(self, timeout, what="reply"):
        deadline = time.monotonic() + timeout
        need = None
        while True:
            if need is None and len(self._rbuf) >= _frames.HEADER_SIZE:
                jl, bl = _frames.unpack_header(bytes(self._rbuf[: _frames.HEADER_SIZE]))
                need = _frames.HEADER_SIZE + jl + bl
            if need is not None and len(self._rbuf) >= need:
                frame = bytes(self._rbuf[:need])
                del self._rbuf[:need]
                h = _frames.HEADER_SIZE
                return _frames.decode_payload(frame[h : h + jl], frame[h + jl :])
            left = deadline - time.monotonic()
            if left <= 0:
                self._fail(WorkerTimeout, f"timeout ({timeout:.1f} s) waiting for {what}")
            events = self.sel.select(min(left, 1.0))
            eof = False
            for key, _ in events:
                if key.data == "err":
                    self._drain_err()
                else:
                    try:
                        b = os.read(self.proc.stdout.fileno(), 1 << 20)
                    except BlockingIOError:
                        continue
                    if not b:
                        eof = True
                    else:
                        self._rbuf += b
            if eof or (not events and self.proc.poll() is not None):
                try:
                    self.proc.wait(5)
                except Exception:
                    pass
                self._fail(
                    WorkerError, f"worker died (rc={self.proc.returncode}) waiting for {what}"
                )

    def request(self, cmd, arrays=None, timeout=120.0, **fields):
        if self.proc.poll() is not None:
            raise WorkerError(
                f"worker is not running (rc={self.proc.returncode})\n{self.stderr_tail()}"
            )
        self._id += 1
        hdr = dict(fields, cmd=cmd, id=self._id)
        deadline = time.monotonic() + timeout
        self._write_all(_frames.encode(hdr, arrays), deadline)
        rep, arr = self._read_frame(max(deadline - time.monotonic(), 0.001), what=cmd)
        if rep.get("id") != self._id:
            self._fail(
                WorkerError, "reply id mismatch: {!r} vs {!r}".format(rep.get("id"), self._id)
            )
        if not rep.get("ok"):
            raise WorkerRequestError(
                "{} failed in worker: {}\n{}".format(
                    cmd, rep.get("error"), rep.get("traceback", "")
                )
            )
        rep.update(arr)
        return rep

    def close(self, timeout=10.0):
        if self.proc.poll() is None:
            try:
                self.request("close", timeout=timeout)
            except WorkerError:
                pass
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill()
        self.sel.close()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def __enter__(self) -> PipeWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
