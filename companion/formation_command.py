"""``companion formation``: ask a troop member to change its formation shape over the swarm link.

    companion formation --to 127.0.0.1:15001 --shape line [--spacing 12] [--target-sysid 1]
                        [--sysid 255] [--signing-key FILE] [--timeout 3]

Sends COMMAND_LONG MAV_CMD_USER_1 (31010; param1 = the shape's index in
:data:`companion.formation.shapes.SHAPES`, param2 = spacing [m], 0 = keep) from
(``--sysid``, 190 MAV_COMP_ID_MISSIONPLANNER) to the member's swarm ``publish`` address,
resending every 0.5 s (``confirmation`` counting up) until a COMMAND_ACK for it arrives
or ``--timeout`` [s] passes. With ``--signing-key`` every frame is signed and only
correctly signed answers count.

Exit status: 0 accepted; 1 refused (the MAV_RESULT and the member's STATUSTEXT are
printed); 2 usage error (unknown shape: the known ones are listed); 3 no answer.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import select
import socket
import sys
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.formation.shapes import SHAPES
from companion.swarm.framing import Address, Decoder, Encoder
from companion.swarm.link import resolve_address
from companion.swarm.messages import (
    MAV_CMD_USER_1,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_RESULT_ACCEPTED,
    command_long,
)
from companion.swarm.sample import MAX_SPACING_M
from uavcore.schema import ConfigError
from uavcore.signing import SigningError, load_key

MAV_COMP_ID_MISSIONPLANNER = 190
MAV_RESULT_IN_PROGRESS = 5
RESEND_S = 0.5
"""Resend period of the command [s]."""
STATUSTEXT_GRACE_S = 0.05
"""After the ACK, wait this long for a STATUSTEXT still in flight [s]."""
EXIT_ACCEPTED, EXIT_REFUSED, EXIT_NO_ANSWER = 0, 1, 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``companion formation`` options."""
    p.add_argument(
        "--to", required=True, metavar="HOST:PORT", help="the member's swarm publish address"
    )
    p.add_argument("--shape", required=True, metavar="NAME", help=f"new shape: {', '.join(SHAPES)}")
    p.add_argument(
        "--spacing",
        type=float,
        default=0.0,
        metavar="M",
        help="new spacing [m] (default 0 = keep the current spacing)",
    )
    p.add_argument(
        "--target-sysid",
        type=int,
        default=0,
        metavar="N",
        help="target_system of the command (default 0: whichever member is at --to)",
    )
    p.add_argument("--sysid", type=int, default=255, metavar="N", help="our sysid (default 255)")
    p.add_argument(
        "--signing-key", type=Path, metavar="FILE", help="MAVLink 2 signing key file of the swarm"
    )
    p.add_argument(
        "--timeout", type=float, default=3.0, metavar="S", help="give up after S seconds (3)"
    )


def _validate(args: argparse.Namespace) -> tuple[int, Address, bytes | None]:
    if args.shape not in SHAPES:
        raise ConfigError(
            "", "--shape", args.shape, f"unknown shape; expected one of {', '.join(SHAPES)}"
        )
    if not (math.isfinite(args.spacing) and 0.0 <= args.spacing <= MAX_SPACING_M):
        raise ConfigError("", "--spacing", args.spacing, f"expected 0..{MAX_SPACING_M:g} m")
    if not 0 <= args.target_sysid <= 255:
        raise ConfigError("", "--target-sysid", args.target_sysid, "expected 0..255")
    if not 1 <= args.sysid <= 255:
        raise ConfigError("", "--sysid", args.sysid, "expected 1..255")
    if not (math.isfinite(args.timeout) and args.timeout > 0.0):
        raise ConfigError("", "--timeout", args.timeout, "expected a time > 0 s")
    try:
        to = resolve_address(args.to)
    except ValueError as exc:
        raise ConfigError("", "--to", args.to, str(exc)) from None
    key = None
    if args.signing_key is not None:
        try:
            key = load_key(args.signing_key)
        except SigningError as exc:
            raise ConfigError("", "--signing-key", None, str(exc)) from None
    return SHAPES.index(args.shape), to, key


def _result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)


def _text(msg: Any) -> str:
    t = msg.text
    if isinstance(t, bytes | bytearray):
        t = t.decode("ascii", "replace")
    return str(t).rstrip("\x00")


class _Session:
    """The socket, the encoder/decoder and what has been heard from the member."""

    def __init__(self, to: Address, sysid: int, key: bytes | None) -> None:
        self.to = to
        self.sysid = sysid
        bind_host = "127.0.0.1" if to[0].startswith("127.") else "0.0.0.0"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind_host, 0))
        self.sock.setblocking(False)
        self.encoder = Encoder(sysid, MAV_COMP_ID_MISSIONPLANNER, key)
        self.decoder = Decoder(key)
        self.texts: list[str] = []
        self.ack: Any = None

    def send(self, frame: bytes) -> None:
        with contextlib.suppress(OSError):  # no route yet: the resend or the timeout decides
            self.sock.sendto(frame, self.to)

    def receive(self, timeout_s: float, target_sysid: int) -> None:
        """Wait up to ``timeout_s`` [s] for datagrams; record STATUSTEXTs and our ACK."""
        try:
            readable, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return
        if not readable:
            return
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return
            except OSError:
                return
            if (str(addr[0]), int(addr[1])) != self.to:
                continue
            decoded = self.decoder.decode(data, self.to, self.encoder.timestamp())
            for msg in decoded.messages:
                self._on_message(msg, target_sysid)

    def _on_message(self, msg: Any, target_sysid: int) -> None:
        if target_sysid and msg.get_srcSystem() != target_sysid:
            return
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self.texts.append(_text(msg))
        elif (
            kind == "COMMAND_ACK"
            and msg.command == MAV_CMD_USER_1
            and msg.target_system in (0, self.sysid)
            and msg.result != MAV_RESULT_IN_PROGRESS
        ):
            self.ack = msg

    def close(self) -> None:
        self.sock.close()


def run(args: argparse.Namespace) -> int:
    """Send the command and report the answer (see the module docstring for exit codes)."""
    shape_code, to, key = _validate(args)
    session = _Session(to, args.sysid, key)
    try:
        deadline = time.monotonic() + args.timeout
        attempt = 0
        while session.ack is None:
            now = time.monotonic()
            if now >= deadline:
                break
            target_compid = 0 if args.target_sysid == 0 else MAV_COMP_ID_ONBOARD_COMPUTER
            msg = command_long(
                args.target_sysid,
                target_compid,
                min(attempt, 255),
                float(shape_code),
                float(args.spacing),
            )
            session.send(session.encoder.pack(msg))
            attempt += 1
            resend_at = min(now + RESEND_S, deadline)
            while session.ack is None and time.monotonic() < resend_at:
                session.receive(resend_at - time.monotonic(), args.target_sysid)
        if session.ack is None:
            print(
                f"companion formation: no answer from {args.to} within {args.timeout:g} s "
                f"({attempt} command(s) sent; is a member's swarm link at that address?)",
                file=sys.stderr,
            )
            return EXIT_NO_ANSWER
        session.receive(STATUSTEXT_GRACE_S, args.target_sysid)
        ack = session.ack
        member = ack.get_srcSystem()
        if ack.result == MAV_RESULT_ACCEPTED:
            print(f"accepted: formation shape '{args.shape}' (member sysid {member})")
            return EXIT_ACCEPTED
        text = "; ".join(session.texts) or "no reason given"
        print(f"refused ({_result_name(int(ack.result))}): {text} (member sysid {member})")
        return EXIT_REFUSED
    finally:
        session.close()
