"""Counter keys of a vehicle endpoint (traffic, drops and rejections)."""

from __future__ import annotations

from enum import StrEnum


class Count(StrEnum):
    """Keys of ``VehicleEndpoint.counters`` (plain strings, so ``counters["bad_crc"]`` works)."""

    RX_DATAGRAMS = "rx_datagrams"
    RX_MESSAGES = "rx_messages"
    """decoded frames that passed every filter and were dispatched"""
    TX_MESSAGES = "tx_messages"
    BAD_CRC = "bad_crc"
    BAD_PREFIX = "bad_prefix"
    """bytes that are not the start of a MAVLink frame"""
    BAD_FRAME = "bad_frame"
    """frames pymavlink rejected for another reason (length, flags, payload)"""
    TRUNCATED = "truncated"
    """datagrams that ended inside a frame"""
    UNKNOWN_ID = "unknown_id"
    MAVLINK1 = "mavlink1"
    """MAVLink 1 frames received (accepted unless signing is on)"""
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"
    STALE = "stale"
    """signed frames of a new stream more than 60 s old"""
    UNSIGNED_ALLOWED = "unsigned_allowed"
    OTHER_TARGET = "other_target"
    """commands and setpoints addressed to another system or component"""
    OWN_ECHO = "own_echo"
    """frames carrying our own sysid/compid (a loop or a duplicate vehicle)"""
    HANDLER_ERROR = "handler_error"
    SEND_ERROR = "send_error"
    RECV_ERROR = "recv_error"
    PARAM_UNKNOWN = "param_unknown"
    SETPOINT_REJECTED = "setpoint_rejected"
    BAD_VALUE = "bad_value"
    """NaN or out-of-range numbers where a number was needed (commands still ACKed)"""
    IGNORED = "ignored"
    """messages understood but deliberately not acted on (e.g. REQUEST_DATA_STREAM on PX4)"""
    SIGNING_SETUP = "signing_setup"
