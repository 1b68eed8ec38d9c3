"""COMMAND_LONG with ACK matching and resends, as MAVSDK does (checklist 4.1).

Each command waits ``timeout_s`` (0.5 s) for its COMMAND_ACK and is resent up to
``resends`` (3) times, so a dead link answers TIMEOUT after about 2 s. IN_PROGRESS
extends the wait to ``in_progress_timeout_s`` (3 s). ACKs are matched by command id
(the autopilot answers from component 1 with us as target; the backend filters that).
A second command with the same id while one is pending supersedes it (the first is
resolved CANCELLED), since the ACKs could not be told apart.

Pure bookkeeping: the caller gives the wall time (``time.monotonic()``) and a send
function; nothing here blocks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass

from companion.link.api import CommandResult

SendCommand = Callable[[int, tuple[float, ...], int], None]
"""send(command id, seven params, confirmation counter)"""


@dataclass
class _Pending:
    command: int
    params: tuple[float, ...]
    future: Future[CommandResult]
    deadline_s: float
    sends: int


class CommandTracker:
    """Pending commands of one link.

    Args:
        send: sends one COMMAND_LONG.
        timeout_s: wait for each ACK [s] (wall).
        resends: resends after the first send.
        in_progress_timeout_s: wait after an IN_PROGRESS ACK [s].
    """

    def __init__(
        self,
        send: SendCommand,
        timeout_s: float = 0.5,
        resends: int = 3,
        in_progress_timeout_s: float = 3.0,
    ) -> None:
        self._send = send
        self.timeout_s = timeout_s
        self.resends = resends
        self.in_progress_timeout_s = in_progress_timeout_s
        self._pending: dict[int, _Pending] = {}

    def submit(self, command: int, params: Sequence[float], now_s: float) -> Future[CommandResult]:
        """Send ``command`` with up to 7 ``params`` now; the future resolves on ACK or timeout."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"params: at most 7, got {len(params)}")
        old = self._pending.pop(command, None)
        if old is not None and not old.future.done():
            old.future.set_result(CommandResult.CANCELLED)
        fut: Future[CommandResult] = Future()
        fut.set_running_or_notify_cancel()
        self._pending[command] = _Pending(command, p, fut, now_s + self.timeout_s, 1)
        self._send(command, p, 0)
        return fut

    def on_ack(self, command: int, result: int, now_s: float) -> bool:
        """Take a COMMAND_ACK; True if it resolved (or extended) a pending command."""
        pend = self._pending.get(command)
        if pend is None:
            return False
        try:
            res = CommandResult(result)
        except ValueError:
            res = CommandResult.FAILED
        if res is CommandResult.IN_PROGRESS:
            pend.deadline_s = now_s + self.in_progress_timeout_s
            return True
        del self._pending[command]
        pend.future.set_result(res)
        return True

    def tick(self, now_s: float) -> None:
        """Resend or time out the commands whose wait is over."""
        for cmd, pend in list(self._pending.items()):
            if now_s < pend.deadline_s:
                continue
            if pend.sends > self.resends:
                del self._pending[cmd]
                pend.future.set_result(CommandResult.TIMEOUT)
                continue
            self._send(cmd, pend.params, pend.sends)
            pend.sends += 1
            pend.deadline_s = now_s + self.timeout_s

    def pending(self) -> int:
        """Commands still waiting for an ACK."""
        return len(self._pending)

    def cancel_all(self) -> None:
        """Resolve every pending command CANCELLED (on close)."""
        for pend in self._pending.values():
            if not pend.future.done():
                pend.future.set_result(CommandResult.CANCELLED)
        self._pending.clear()
