"""Item 5: the pymavlink autopilot link signs and verifies against ``sitl-sim --signing-key``.

Starts the SITL (PX4 persona, real time) on a free block of loopback ports; the fixture
ends it by PID. A correctly keyed link hears the autopilot and gets its commands
answered; an unkeyed link hears it but is ignored; a wrongly keyed link hears nothing.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.link.profiles import PX4
from companion.link.pymavlink_link import PymavlinkLink

from .conftest import KEY, OTHER_KEY

pytestmark = pytest.mark.sitl


def _link(sim, key: bytes | None) -> PymavlinkLink:
    link = PymavlinkLink(f"udpin:127.0.0.1:{sim.api_port(0)}", 1, PX4, signing_key=key)
    link.connect()
    return link


def test_pymavlink_link_with_signing_sitl(sitl_process, tmp_path: Path) -> None:
    keyfile = tmp_path / "autopilot.key"
    keyfile.write_text(KEY.hex() + "\n")
    sim = sitl_process("--quiet", "--no-gcs-link", "--signing-key", str(keyfile))

    link = _link(sim, KEY)
    try:
        info = link.wait_heartbeat(5.0)
        assert info is not None and info.sysid == 1
        assert link.get_param("MIS_TAKEOFF_ALT", timeout_s=3.0) is not None  # signed: answered
        mav = link._conn.mav  # the parser verified the SITL's frames with our key
        assert mav.signing.goodsig_count > 0 and mav.signing.badsig_count == 0
    finally:
        link.close()

    unsigned = _link(sim, None)
    try:
        assert unsigned.wait_heartbeat(5.0) is not None  # no key: accepts signed frames
        assert unsigned.get_param("MIS_TAKEOFF_ALT", timeout_s=1.5) is None  # SITL drops ours
    finally:
        unsigned.close()

    wrong = _link(sim, OTHER_KEY)
    try:
        assert wrong.wait_heartbeat(1.5) is None  # every frame fails our check
        assert wrong._conn.mav.signing.badsig_count > 0
    finally:
        wrong.close()
