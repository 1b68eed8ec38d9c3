"""Message signing (checklist 8.6): key files, unsigned/bad/replayed frames, RADIO_STATUS."""

from __future__ import annotations

import hashlib

import pytest

from sitl_sim.mavlink import SigningConfig, SigningError
from sitl_sim.mavlink.signing import key_from_text, load_key
from tests.sitl_mavlink import Harness, raw_encoder

KEY = bytes(range(32))


def test_key_file_hex_and_passphrase(tmp_path) -> None:
    hexfile = tmp_path / "k.hex"
    hexfile.write_text(KEY.hex().upper() + "\n")
    assert load_key(hexfile) == KEY
    assert key_from_text("  correct horse \n") == hashlib.sha256(b"correct horse").digest()
    (tmp_path / "empty").write_text(" \n")
    with pytest.raises(SigningError, match="empty"):
        load_key(tmp_path / "empty")
    with pytest.raises(SigningError, match="cannot read"):
        load_key(tmp_path / "missing")
    with pytest.raises(SigningError):
        SigningConfig(b"short")


@pytest.fixture
def signed(tmp_path):
    keyfile = tmp_path / "vehicle.key"
    keyfile.write_text(KEY.hex())
    h = Harness(signing=keyfile, client_key=KEY)
    try:
        h.hello()
        yield h
    finally:
        h.close()


def acks_after(h: Harness, frame: bytes) -> list:
    h.client.write(frame)
    return [m for m in h.run(0.01) if m.get_type() == "COMMAND_ACK"]


@pytest.mark.sitl
def test_signed_link(signed: Harness) -> None:
    h = signed
    # our output is signed and verifies with the key at the client
    hb = [m for m in h.run(1.1) if m.get_type() == "HEARTBEAT"]
    assert hb and all(m.get_signed() for m in hb)
    assert h.client.mav.signing.goodsig_count > 0 and h.client.mav.signing.badsig_count == 0

    # a signed command is ACKed
    cmd = h.client.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    frame = cmd.pack(h.client.mav)
    acks = acks_after(h, frame)
    assert [a.result for a in acks] == [0] and h.fw.armed

    # the same frame again: replayed timestamp, dropped
    h.fw.armed = False
    assert acks_after(h, frame) == [] and not h.fw.armed
    assert h.ep.counters["replay"] == 1

    # unsigned: dropped
    plain = raw_encoder()
    unsigned = plain.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(plain)
    assert acks_after(h, unsigned) == [] and not h.fw.armed
    assert h.ep.counters["unsigned"] == 1

    # signed with another key: dropped
    other = raw_encoder()
    other.signing.secret_key = b"\x01" * 32
    other.signing.sign_outgoing = True
    other.signing.timestamp = h.client.mav.signing.timestamp + 10
    forged = other.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(other)
    assert acks_after(h, forged) == []
    assert h.ep.counters["bad_signature"] == 1

    # unsigned RADIO_STATUS is accepted
    before = h.ep.counters.get("unsigned_allowed", 0)
    h.client.write(plain.radio_status_encode(200, 190, 0, 0, 50, 0, 0).pack(plain))
    h.tick()
    assert h.ep.counters["unsigned_allowed"] == before + 1


@pytest.mark.sitl
def test_setup_signing_disables_with_signed_zero_key(signed: Harness) -> None:
    h = signed
    h.client.mav.setup_signing_send(1, 1, [0] * 32, 0)
    h.run(0.01)
    assert h.ep.counters["signing_setup"] == 1 and not h.ep.signing.enabled
    h.client.disable_signing()
    plain_ack = h.command(400, 1.0)
    assert [a.result for a in plain_ack] == [0]
    assert not plain_ack[0].get_signed()


@pytest.mark.sitl
def test_unsigned_link_accepts_everything_and_setup_enables() -> None:
    h = Harness()
    try:
        h.hello()
        assert [a.result for a in h.command(400, 1.0)] == [0]
        h.client.mav.setup_signing_send(1, 1, list(KEY), 0)
        h.run(0.01)
        assert h.command(400, 1.0) == []  # unsigned now dropped
        h.client.setup_signing(KEY, sign_outgoing=True)
        acks = h.command(400, 1.0)
        assert [a.result for a in acks] == [0] and acks[0].get_signed()
    finally:
        h.close()
