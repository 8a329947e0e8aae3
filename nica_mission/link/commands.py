"""Commands and parameters over a :class:`~nica_mission.link.pymavlink_backend.MavlinkConnection`.

* COMMAND_LONG answered by COMMAND_ACK (MAVLink command protocol): sent again with ``confirmation`` + 1 until
  an ACK for that command arrives, ``retries`` times.
* PARAM_REQUEST_READ / PARAM_SET answered by PARAM_VALUE (parameter protocol); names are at most 16
  characters. ArduPilot keeps every parameter as a float; ``param_type`` says how it is stored.
* MAV_CMD_SET_MESSAGE_INTERVAL asks for a message on this link at a rate (ArduPilot sends most telemetry
  only on a link that asked for it).

Messages other than the awaited answer that arrive meanwhile are dropped, so call these before a receive
loop that must see everything, or pass ``on_other`` to see them.
"""

from __future__ import annotations

import time

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_PARAM_TYPE_REAL32 = 9


def command(link, vehicle, cmd: int, *params: float, ack_timeout_s: float = 1.5, retries: int = 2,
            on_other=None) -> int | None:
    """Send COMMAND_LONG ``cmd`` with up to 7 params; the MAV_RESULT of its COMMAND_ACK, None if unanswered."""
    p = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(retries + 1):
        link.send(link.mav.command_long_encode(vehicle.system, vehicle.component, cmd, min(confirmation, 255), *p))
        deadline = time.monotonic() + ack_timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            msg = link.recv(("COMMAND_ACK",) if on_other is None else None, left, system=vehicle.system)
            if msg is None:
                break
            if msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                if msg.result == 5:  # IN_PROGRESS: the final ACK follows
                    deadline = time.monotonic() + ack_timeout_s
                    continue
                return int(msg.result)
            if on_other is not None:
                on_other(msg)
    return None


def result_text(result: int | None) -> str:
    return "no COMMAND_ACK" if result is None else "MAV_RESULT_" + MAV_RESULT_NAMES.get(result, str(result))


def set_message_interval(link, vehicle, msg_id: int, rate_hz: float, **kwargs) -> int | None:
    """Ask for message ``msg_id`` at ``rate_hz`` on this link; the MAV_RESULT (None: no answer)."""
    return command(link, vehicle, MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz, **kwargs)


def get_param(link, vehicle, name: str, *, timeout_s: float = 1.5, retries: int = 2) -> float | None:
    """The value of parameter ``name``, or None when the vehicle does not answer (it has no such parameter)."""
    for _ in range(retries + 1):
        link.send(link.mav.param_request_read_encode(vehicle.system, vehicle.component, name.encode(), -1))
        msg = _param_value(link, vehicle, name, timeout_s)
        if msg is not None:
            return float(msg.param_value)
    return None


def set_param(link, vehicle, name: str, value: float, *, param_type: int = MAV_PARAM_TYPE_REAL32,
              timeout_s: float = 1.5, retries: int = 2) -> float | None:
    """Set ``name`` to ``value``; the value the vehicle reports back (None: no answer)."""
    for _ in range(retries + 1):
        link.send(link.mav.param_set_encode(vehicle.system, vehicle.component, name.encode(), float(value),
                                            param_type))
        msg = _param_value(link, vehicle, name, timeout_s)
        if msg is not None:
            return float(msg.param_value)
    return None


def _param_value(link, vehicle, name: str, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        msg = link.recv(("PARAM_VALUE",), left, system=vehicle.system)
        if msg is not None and msg.param_id == name:
            return msg

