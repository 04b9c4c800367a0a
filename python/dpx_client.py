"""A Python client of `dpx-edge serve`, over iceoryx2 (the wheel of the
crate's version, 0.10.0).

The ctypes structs mirror `dpx_shared::wire` field for field (docs/wire.md):
the same iceoryx2 type names, sizes and alignment, checked at import.

    client = DpxClient("my-service")
    client.info  # {"obs_dim": 2, "goal_dim": 2, "action_dim": 2, "default_n": 16, ...}
    resp = client.decide(obs, goal, n=16, deadline_s=0.001)
    if resp.status == Status.OK: apply(resp.action[: resp.action_len])
"""
import ctypes
import enum
import time

import iceoryx2 as iox2

WIRE_VERSION = 3
MAX_DIM = 128
MAX_ACTION = 16
# DecisionRequest.flags: the most candidates, up to n, that fit the deadline.
FIT_DEADLINE = 1


class Status(enum.IntEnum):
    """`DecisionResponse.status` (docs/wire.md)."""

    OK = 0
    BAD_VERSION = 1
    BAD_LENGTH = 2
    NON_FINITE = 3
    BAD_N = 4
    BAD_SELECT = 5
    INTERNAL = 6
    DEADLINE_PASSED = 7
    WOULD_MISS = 8
    LATE = 9


class DecisionRequest(ctypes.Structure):
    """`dpx_shared::wire::DecisionRequest`."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("obs_len", ctypes.c_uint32),
        ("goal_len", ctypes.c_uint32),
        ("n", ctypes.c_uint32),
        ("select", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("noise_key", ctypes.c_uint64),
        ("deadline_ns", ctypes.c_uint64),
        ("obs", ctypes.c_float * MAX_DIM),
        ("goal", ctypes.c_float * MAX_DIM),
    ]

    @staticmethod
    def type_name():
        return "DpxDecisionRequest"


class DecisionResponse(ctypes.Structure):
    """`dpx_shared::wire::DecisionResponse`."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("action_len", ctypes.c_uint32),
        ("chosen", ctypes.c_uint32),
        ("n", ctypes.c_uint32),
        ("score", ctypes.c_float),
        ("compute_ns", ctypes.c_uint64),
        ("action", ctypes.c_float * MAX_ACTION),
    ]

    @staticmethod
    def type_name():
        return "DpxDecisionResponse"


# The layout is a contract with the Rust side (docs/wire.md).
assert (ctypes.sizeof(DecisionRequest), ctypes.alignment(DecisionRequest)) == (1072, 8)
assert (ctypes.sizeof(DecisionResponse), ctypes.alignment(DecisionResponse)) == (104, 8)
assert DecisionRequest.deadline_ns.offset == 40 and DecisionRequest.obs.offset == 48
assert DecisionResponse.action.offset == 40


# The decide service's attributes: what the served bundle takes (docs/wire.md,
# "What the server serves"); every value but `env` is a whole number.
INFO_KEYS = ["wire_version", "obs_dim", "goal_dim", "action_dim", "default_n", "max_n", "env"]


def service_info(attributes):
    """The server's `dpx.*` attributes as a dict, numbers as ints."""
    info = {}
    for key in INFO_KEYS:
        values = attributes.key_values(iox2.AttributeKey.new(f"dpx.{key}"))
        if not values:
            raise ConnectionError(f"the service has no dpx.{key} attribute: not a dpx server")
        text = values[0].to_string()
        info[key] = text if key == "env" else int(text)
    return info


class NoAnswer(Exception):
    """No response before the deadline (or the timeout)."""


class DpxClient:
    """One connection to the decision service `name`. With `spin=True` it
    polls for its answer instead of sleeping on the `answered` event (lower
    latency, a core busy while it waits; docs/wire.md). `info` says what the
    server takes: observation, goal and action widths, default and largest N.
    The ports outlive a server restart: after one, `decide` is answered by
    the new server."""

    def __init__(self, name, connect_timeout_s=10.0, spin=False):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self._node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
        service = f"dpx/{name}/decide"
        end = time.monotonic() + connect_timeout_s
        while True:
            try:
                rr = (
                    self._node.service_builder(iox2.ServiceName.new(service))
                    .request_response(DecisionRequest, DecisionResponse)
                    .open()
                )
                if rr.dynamic_config.number_of_servers > 0:
                    break
            except Exception:
                pass
            if time.monotonic() > end:
                raise ConnectionError(f"no decision service named '{name}' is running")
            time.sleep(0.02)
        self.info = service_info(rr.attributes)
        self._client = rr.client_builder().create()
        self._requested = self._event(f"dpx/{name}/requested").notifier_builder().create()
        self._answered = None if spin else self._event(f"dpx/{name}/answered").listener_builder().create()
        self._seq = 0

    def _event(self, name):
        # Opened, never created: the server made it before its decide port,
        # with its own settings (docs/wire.md, "Connecting").
        return self._node.service_builder(iox2.ServiceName.new(name)).event().open()

    def decide(self, obs, goal, n=0, select=0, noise_key=0, deadline_s=None, timeout_s=1.0, fit=False):
        """One decision; returns the `DecisionResponse` (check `.status`), or
        raises `NoAnswer` when none came within `deadline_s` (or `timeout_s`
        without a deadline). With `fit` and a deadline the server uses the
        most candidates, up to `n`, that fit it (the response's `n`)."""
        self._seq += 1
        req = DecisionRequest(
            version=WIRE_VERSION,
            obs_len=len(obs),
            goal_len=len(goal),
            n=n,
            select=select,
            flags=FIT_DEADLINE if fit else 0,
            seq=self._seq,
            noise_key=noise_key,
        )
        for i, v in enumerate(obs):
            req.obs[i] = v
        for i, v in enumerate(goal):
            req.goal[i] = v
        wait = timeout_s if deadline_s is None else deadline_s
        end_ns = time.monotonic_ns() + int(wait * 1e9)
        if deadline_s is not None:
            # The server reads CLOCK_MONOTONIC, which time.monotonic_ns() is.
            req.deadline_ns = end_ns
        pending = self._client.send_copy(req)
        self._requested.notify()
        while True:
            # The clock before the poll, so that a stall between the two
            # cannot make an answer that came in time look missing.
            left = end_ns - time.monotonic_ns()
            resp = pending.receive()
            if resp is not None:
                answer = DecisionResponse.from_buffer_copy(resp.payload().contents)
                if answer.seq == self._seq:
                    return answer
            if left <= 0:
                raise NoAnswer(f"no answer within {wait} s")
            if self._answered is not None:
                self._answered.timed_wait(iox2.Duration.from_micros(max(1, left // 1000)))
