"""Reconfiguration commands on the swarm link, and the ``companion formation`` CLI."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.cli import main
from companion.formation.shapes import SHAPES
from companion.swarm.link import MAV_CMD_USER_1, SwarmLink

from .conftest import KEY, FakePeer, addr, free_port, pump, settle


def _command(peer: FakePeer, p1: float, p2: float, *, target: tuple[int, int] = (2, 191),
             command: int = MAV_CMD_USER_1) -> bytes:  # fmt: skip
    return peer.pack(
        mavlink2.MAVLink_command_long_message(*target, command, 0, p1, p2, 0, 0, 0, 0, 0)
    )


def _replies(peer: FakePeer) -> list[Any]:
    return list(mavlink2.MAVLink(None).parse_buffer(peer.recv()) or [])


def test_commands_queued_denied_unsupported(links, fake_peers) -> None:
    pb = free_port()
    b = links(pb, [], sysid=2)
    gcs = fake_peers(free_port(), sysid=255)  # any address may command
    gcs.send(_command(gcs, SHAPES.index("line"), 12.5), pb)
    gcs.send(_command(gcs, SHAPES.index("v"), 0.0, target=(0, 0)), pb)  # broadcast
    assert pump(b, lambda: b.counters["commands"] == 2)
    cmds = b.take_commands()
    assert [(c.shape, c.spacing_m, c.sender_sysid) for c in cmds] == [
        ("line", 12.5, 255),
        ("v", 0.0, 255),
    ]
    assert cmds[0].address == ("127.0.0.1", gcs.sock.getsockname()[1])
    assert b.take_commands() == []

    b.answer(cmds[0], 0, "formation line")
    st, ack = _replies(gcs)
    assert st.get_type() == "STATUSTEXT" and st.text == "formation line"
    assert (ack.command, ack.result, ack.target_system) == (MAV_CMD_USER_1, 0, 255)

    for p1, p2 in ((math.nan, 0.0), (len(SHAPES), 0.0), (0.0, math.inf), (0.0, -2.0)):
        gcs.send(_command(gcs, p1, p2), pb)
        b.wait(1.0)
        st, ack = _replies(gcs)
        assert ack.result == mavlink2.MAV_RESULT_DENIED
        assert "formation:" in st.text
    assert b.counters["commands_denied"] == 4 and b.take_commands() == []

    gcs.send(_command(gcs, 0, 0, command=400), pb)  # arm: not ours
    b.wait(1.0)
    (ack,) = _replies(gcs)
    assert (ack.command, ack.result) == (400, mavlink2.MAV_RESULT_UNSUPPORTED)

    gcs.send(_command(gcs, 0, 0, target=(9, 191)), pb)  # another system's
    gcs.send(_command(gcs, 0, 0, target=(2, 1)), pb)  # the autopilot's
    settle(b)
    assert b.counters["rx_other_target"] == 2 and b.take_commands() == []


@contextmanager
def _member(link: SwarmLink, result: int, text: str) -> Iterator[list[str]]:
    """Serve ``link`` in a thread, answering every command with ``result``."""
    shapes: list[str] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            link.wait(0.02)
            for cmd in link.take_commands():
                shapes.append(cmd.shape)
                link.answer(cmd, result, text)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield shapes
    finally:
        stop.set()
        t.join(timeout=5.0)


def test_cli_accepted(links, capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    link = links(port, [], sysid=1)
    with _member(link, 0, "formation line") as shapes:
        rc = main(["formation", "--to", addr(port), "--shape", "line", "--spacing", "8"])
    assert rc == 0 and shapes == ["line"]
    assert capsys.readouterr().out.strip() == "accepted: formation shape 'line' (member sysid 1)"


def test_cli_refused(links, capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    link = links(port, [], sysid=3)
    with _member(link, mavlink2.MAV_RESULT_DENIED, "no custom offsets configured"):
        rc = main(["formation", "--to", addr(port), "--shape", "custom", "--target-sysid", "3"])
    assert rc == 1
    out = capsys.readouterr().out
    assert "refused (DENIED): no custom offsets configured" in out


def test_cli_signed(links, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    keyfile = tmp_path / "swarm.key"
    keyfile.write_text(KEY.hex())
    port = free_port()
    link = links(port, [], sysid=1, signing_key=KEY)
    with _member(link, 0, "ok") as shapes:
        argv = ["formation", "--to", addr(port), "--shape", "v"]
        # answered: the timeout only bounds a loaded machine's delays
        assert main([*argv, "--timeout", "5", "--signing-key", str(keyfile)]) == 0
        # unsigned: dropped by the member, never answered (sent, then re-sent every 0.5 s)
        assert main([*argv, "--timeout", "2"]) == 3
        deadline = time.monotonic() + 5.0  # the member's thread counts what it has read
        while link.counters["sig_unsigned"] < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    assert shapes == ["v"] and link.counters["sig_unsigned"] >= 2
    assert "no answer from" in capsys.readouterr().err


def test_cli_no_answer_within_timeout(capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    t0 = time.monotonic()
    rc = main(["formation", "--to", addr(port), "--shape", "line", "--timeout", "1"])
    elapsed = time.monotonic() - t0
    assert rc == 3 and 1.0 <= elapsed < 4.0  # the timeout, then it gives up
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"no answer from 127.0.0.1:{port} within 1 s" in err[0]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--shape", "hexagon"], ["hexagon", *SHAPES]),
        (["--shape", "line", "--spacing", "nan"], ["--spacing"]),
        (["--shape", "line", "--timeout", "0"], ["--timeout"]),
        (["--shape", "line", "--sysid", "0"], ["--sysid"]),
    ],
)
def test_cli_usage_errors_exit_2(
    argv: list[str], words: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["formation", "--to", "127.0.0.1:1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("companion: error:")
    assert all(w in err[0] for w in words)


def test_cli_missing_key_file_and_bad_address(tmp_path: Path, capsys) -> None:
    argv = ["formation", "--shape", "line", "--to"]
    assert main([*argv, "127.0.0.1:1", "--signing-key", str(tmp_path / "none.key")]) == 2
    assert main([*argv, "nohostport"]) == 2
    assert main(["formation", "--shape", "line"]) == 2  # --to is required
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(e.startswith("companion: error:") for e in err)
