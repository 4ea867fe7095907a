"""How a ``da2`` command ends when the machine, not the input, stops it: one line, one status.

``flows.cli.main`` runs every command inside ``guarded``:

- **SIGINT / SIGTERM** (Ctrl-C, ``kill``, a scheduler's stop): the first signal prints
  ``da2 <command>: interrupted; nothing half-written; re-run to resume`` on stderr, silences
  the process's own stdout and stderr (no library's traceback or shutdown chatter follows),
  kills the command's child processes (the temporary Prefect server, process-pool and Dask
  workers: each would be stopped by its owner's exit anyway), and unwinds the command (a
  ``KeyboardInterrupt``) so its ``finally`` blocks remove their temporary files and folders.
  The process exits with status 130 when the unwinding ends, or ``INTERRUPT_GRACE_S`` after the
  signal, whichever comes first (a task thread in the middle of a computation is not waited
  for); a second signal exits at once. Nothing is half-written because every file a command
  writes is written under a temporary name and renamed when complete (``store/warehouse.py``),
  and every run starts by removing the temporary files of writers that are gone. The signal
  is seen even while the main thread is inside a long C call (a DuckDB query, a torch step):
  ``signal.set_wakeup_fd`` wakes a watcher thread.
- **A closed stdout** (``da2 sql ... | head``): nothing more is written, no traceback,
  status 141 (what a shell reports for a process killed by SIGPIPE).
- **The system refusing a write or a read** (``OSError``: disk full, permission denied,
  read-only file system, ...), anywhere in a command: one line naming the file and the reason,
  status ``EXIT_BAD_INPUT`` (2) for a path the user cannot read or write (or that is not
  there, or is a folder where a file belongs), ``EXIT_SYSTEM`` (4) for a full disk or quota and
  any other error of the operating system. An error that names no errno (torch's "file write
  failed") while the command's folder has under ``DISK_FULL_FREE_BYTES`` free is the full disk.
  A dataset run stops at the first task the full disk fails (``flows.pipeline``), and a stage
  command's summary is that one line too (``common.print_failures``).
- **A Prefect API that does not answer** (``PREFECT_API_URL`` set, nothing at ``/health``):
  checked before a flow command (``FLOW_COMMANDS``) starts anything; one line, status 2.

The statuses are documented in docs/running.md ("Settings, checks and exit statuses").
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from flows.cli import common
from flows.cli.common import EXIT_BAD_INPUT

EXIT_SYSTEM = 4  # the operating system failed the command: disk full, quota, I/O error
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a process ended by Ctrl-C
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports `... | head`'s writer
INTERRUPT_GRACE_S = 5.0  # after a signal, how long the command may unwind (remove its temporary
#   files) before the process exits anyway; with the watcher's start-up, well under the 10 s
#   the reliability promise gives (docs/warehouse.md)
INTERRUPTED = "interrupted; nothing half-written; re-run to resume"
DISK_FULL_FREE_BYTES = 1 << 20  # below this much free space, a failed write is a full disk
API_PROBE_TIMEOUT_S = 3.0  # a PREFECT_API_URL that does not answer /health in this is down
FLOW_COMMANDS = frozenset(  # the commands that run a Prefect flow (they need its API; `serve`
    {"dataset", "render", "physics", "lift", "reach", "train", "evaluate", "closed-loop"}
)  # checks it itself, after its --cron)

_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}
_REFUSED = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOENT, errno.ENOTDIR, errno.EISDIR}
_MESSAGES = {  # what errno-less errors (pyarrow, DuckDB) say for the same faults
    "No space left on device": errno.ENOSPC,
    "Disk quota exceeded": errno.EDQUOT,
    "Permission denied": errno.EACCES,
    "Read-only file system": errno.EROFS,
}


# ------------------------------------------------------------------------------ signals


class _Interruption:
    """The state of one guarded command's signal handling (one per ``guarded`` call)."""

    def __init__(self, command: str) -> None:
        self.command = command
        self.begun = False
        self.lock = threading.Lock()
        self.saved: dict[int, Any] = {}
        self.wakeup: tuple[int, int] | None = None
        self.saved_wakeup = -1

    def install(self) -> bool:
        """Install the handlers (main thread only; elsewhere: False, nothing installed)."""
        if threading.current_thread() is not threading.main_thread():
            return False
        read, write = os.pipe()
        os.set_blocking(write, False)
        self.wakeup = (read, write)
        for signum in (signal.SIGINT, signal.SIGTERM):
            self.saved[signum] = signal.signal(signum, self._on_signal)
        self.saved_wakeup = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        threading.Thread(target=self._watch, args=(read,), daemon=True).start()
        return True

    def restore(self) -> None:
        if self.wakeup is None:
            return
        signal.set_wakeup_fd(self.saved_wakeup)
        for signum, handler in self.saved.items():
            signal.signal(signum, handler)
        os.close(self.wakeup[1])  # the watcher's read returns b"": it stops
        self.wakeup = None

    def _on_signal(self, signum, frame) -> None:
        """The Python-level handler (main thread, between bytecodes): begin, then unwind."""
        self.begin()
        raise KeyboardInterrupt

    def _watch(self, read: int) -> None:
        """A thread woken by every signal (``set_wakeup_fd``), even while the main thread is
        inside a C call that does not run Python's handlers: the first begins, a second ends
        the process at once."""
        seen = 0
        while True:
            try:
                data = os.read(read, 64)
            except OSError:
                return
            if not data:
                os.close(read)
                return
            seen += sum(1 for byte in data if byte in (signal.SIGINT, signal.SIGTERM))
            if seen >= 2:
                self.exit()
            elif seen == 1:
                self.begin()

    def begin(self) -> None:
        """The first signal: the one line, silence, children killed, the grace timer."""
        if not self.lock.acquire(blocking=False):
            return  # the other thread is beginning it
        try:
            if self.begun:
                return
            self.begun = True
            _write_line(f"da2 {self.command}: {INTERRUPTED}")
            _silence()
            kill_children()
            threading.Thread(target=self._grace, daemon=True).start()
        finally:
            self.lock.release()

    def _grace(self) -> None:
        time.sleep(INTERRUPT_GRACE_S)
        self.exit()

    def exit(self) -> None:
        if not self.begun:
            self.begun = True
            _write_line(f"da2 {self.command}: {INTERRUPTED}")
            _silence()
        kill_children()
        os._exit(EXIT_INTERRUPTED)


def _write_line(line: str) -> None:
    """One line on fd 2, below Python's buffered sys.stderr (whose lock another thread may
    hold when the signal comes)."""
    with contextlib.suppress(OSError):
        sys.stderr.flush()
    with contextlib.suppress(OSError):
        os.write(2, (line + "\n").encode())


def _silence() -> None:
    """Point fds 1 and 2 at /dev/null: whatever this process still prints is dropped."""
    with contextlib.suppress(OSError):
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)


def kill_children() -> None:
    """SIGKILL every descendant process of this one (servers and workers it started)."""
    import psutil

    try:
        children = psutil.Process(os.getpid()).children(recursive=True)
    except psutil.Error:
        return
    for child in children:
        with contextlib.suppress(psutil.Error):
            child.kill()


# ------------------------------------------------------------------------------ errors


def os_error_code(error: BaseException) -> int | None:
    """The errno of an operating-system fault behind ``error`` (its own, a cause's, or one
    named in the message of an errno-less pyarrow/DuckDB error), or None."""
    seen: set[int] = set()
    current: BaseException | None = error
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        code = getattr(current, "errno", None)
        if isinstance(current, OSError) and isinstance(code, int):
            return code
        for text, value in _MESSAGES.items():
            if text in str(current):
                return value
        current = current.__cause__ or current.__context__
    return None


def system_fault(error: BaseException) -> tuple[int, str] | None:
    """(exit status, one line) for an operating-system fault, or None for anything else."""
    code = os_error_code(error)
    if code is None:
        return None
    where = _filename(error)
    reason = os.strerror(code).lower()
    if code in _FULL:
        return EXIT_SYSTEM, (
            f"{where + ': ' if where else ''}{reason}: free space and re-run "
            "(nothing half-written; the run resumes)"
        )
    if code in _REFUSED:
        return EXIT_BAD_INPUT, f"{where + ': ' if where else ''}{reason}"
    return EXIT_SYSTEM, f"{where + ': ' if where else ''}{reason} ({type(error).__name__})"


def _filename(error: BaseException) -> str:
    current: BaseException | None = error
    while current is not None:
        name = getattr(current, "filename", None)
        if name:
            return str(name)
        current = current.__cause__ or current.__context__
    return ""


def check_prefect_api() -> None:
    """One line, exit 2, when PREFECT_API_URL names a server that does not answer: before a
    flow command starts anything (a flow would retry, then fail in a wall of traceback)."""
    url = os.environ.get("PREFECT_API_URL")
    if not url:
        return
    import httpx

    try:
        httpx.get(url.rstrip("/") + "/health", timeout=API_PROBE_TIMEOUT_S).raise_for_status()
    except httpx.HTTPError as error:
        common.fail(
            f"no Prefect server answers at PREFECT_API_URL={url} ({type(error).__name__}); "
            "start it (`make ui`) or unset PREFECT_API_URL to use a temporary one"
        )


def _full_disk(paths: list[Path]) -> Path | None:
    """The first of ``paths`` (or its nearest existing folder) on a file system with less than
    ``DISK_FULL_FREE_BYTES`` free, or None: an error that names no errno (torch's "file write
    failed") on a full disk is the full disk."""
    for path in paths:
        folder = Path(path)
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        try:
            if shutil.disk_usage(folder).free < DISK_FULL_FREE_BYTES:
                return Path(path)
        except OSError:
            continue
    return None


@contextlib.contextmanager
def guarded(
    command: str, paths: list[Path] | None = None
) -> Iterator[Callable[[Callable[[], int]], int]]:
    """Run a command with the signal handling and fault mapping of the module docstring.

    paths : the folders and files the command writes (its warehouse, output): named in the
        line of a fault that names no file, and checked for a full disk.
    Yields ``call``: ``call(run)`` runs ``run()`` and returns its status, or the status of the
    fault it met (its one line printed). An interrupted command never returns: the process
    exits with EXIT_INTERRUPTED once it has unwound (or the grace period ran out).
    """
    paths = paths or []
    interruption = _Interruption(command)
    installed = interruption.install()

    def call(run: Callable[[], int]) -> int:
        try:
            if command in FLOW_COMMANDS:
                check_prefect_api()
            status = run()
            sys.stdout.flush()  # a closed pipe is found here, not at the interpreter's exit
            return status
        except KeyboardInterrupt:
            if not installed:
                raise
            interruption.exit()
            raise  # not reached
        except BrokenPipeError:
            _silence()
            return EXIT_BROKEN_PIPE
        except Exception as error:
            if interruption.begun:
                interruption.exit()
            fault = system_fault(error)
            full = _full_disk(paths) if fault is None else None
            if full is not None:
                fault = system_fault(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)))
            if fault is None:
                raise
            status, line = fault
            if not _filename(error) and paths:
                line = f"{full or paths[0]}: {line}"
            print(f"da2 {command}: error: {line}", file=sys.stderr)
            return status

    try:
        yield call
        if interruption.begun:
            interruption.exit()  # the command caught the interrupt and returned
    finally:
        interruption.restore()
