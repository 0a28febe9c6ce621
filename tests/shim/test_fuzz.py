"""Fuzz: >= 100,000 random and mutated MAVLink frames into a vehicle's UDP port, then fly it.

Frames: well-formed messages with hostile values (NaN, inf, 1e30, random commands, masks,
frames, sequence numbers, counts, wrong targets), bit-flipped and truncated copies, random
payloads under a valid CRC (so they decode into random field values), MAVLink 1 frames and
plain noise. While it runs, the vehicle must stay inside its envelope; afterwards the server
is still serving, no parameter changed, and MAVSDK arms it, takes off and lands.
"""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct

import numpy as np
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.dialects.v20 import common as mavlink2
from shim_helpers import first, mavsdk_systems, mission, poll_until, served, wait_armable

from fieldbci.shim.params import param_specs

N_FRAMES = 100_000
SPECIAL = [0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e30, -1e30, 21196.0, 3.0, 4.0, 6.0, 1e-40]
COMMANDS = [400, 22, 21, 20, 176, 178, 179, 192, 300, 224, 512, 511, 510, 520, 410, 246, 185, 31000]
MASKS = [2503, 2552, 2496, 0, 0xFFFF, 7, 56, 448, 1024]
FRAMES = [1, 7, 8, 9, 0, 3, 6, 255]


class _Rng(random.Random):
    """numpy-like names over the stdlib generator (numpy's scalar calls are 10x slower here)."""

    def integers(self, lo: int, hi: int) -> int:
        return self.randrange(lo, hi)

    def normal(self, mu: float, sigma: float) -> float:
        return self.gauss(mu, sigma)

    def noise(self, n: int) -> bytes:
        return self.randbytes(n)


class Fuzzer:
    def __init__(self, seed: int, sysid: int, names: list[str]) -> None:
        self.rng = _Rng(seed)
        self.mav = mavlink2.MAVLink(file=None, srcSystem=255, srcComponent=190)
        self.names = names
        self.msg_ids = sorted(mavlink2.mavlink_map)
        self.sysid = sysid

    def _f(self) -> float:
        r = self.rng
        return float(r.choice(SPECIAL)) if r.random() < 0.6 else r.normal(0.0, 10.0 ** r.integers(0, 6))

    def _target(self) -> int:
        return int(self.rng.choice([self.sysid] * 8 + [0, 7, 255]))

    def semantic(self) -> mavlink2.MAVLink_message:
        r, f, t, m = self.rng, self._f, self._target, self.mav
        kind = int(r.integers(0, 12))
        if kind <= 2:
            return m.command_long_encode(t(), int(r.choice([1, 0, 5])), int(r.choice(COMMANDS)), int(r.integers(0, 3)),
                                         f(), f(), f(), f(), f(), f(), f())
        if kind == 3:
            return m.command_int_encode(t(), 1, int(r.choice(FRAMES)), int(r.choice(COMMANDS)), 0, 0, f(), f(), f(), f(),
                                        int(r.integers(-2**31, 2**31)), int(r.integers(-2**31, 2**31)), f())
        if kind <= 5:
            return m.set_position_target_local_ned_encode(0, t(), 1, int(r.choice(FRAMES)), int(r.choice(MASKS)),
                                                          f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f())
        if kind == 6:
            return m.set_position_target_global_int_encode(0, t(), 1, int(r.choice([5, 6, 0, 1])), int(r.choice(MASKS)),
                                                           int(r.integers(-2**31, 2**31)), int(r.integers(-2**31, 2**31)),
                                                           f(), f(), f(), f(), f(), f(), f(), f(), f())
        if kind == 7:
            return m.mission_count_encode(t(), 1, int(r.choice([0, 1, 4, 1001, 65535])), int(r.choice([0, 1, 2, 255])))
        if kind == 8:
            return m.mission_item_int_encode(t(), 1, int(r.integers(0, 6)), int(r.choice(FRAMES)),
                                             int(r.choice([16, 19, 20, 21, 22, 93, 178, 177, 0])), 0, 1, f(), f(), f(), f(),
                                             int(r.integers(-2**31, 2**31)), int(r.integers(-2**31, 2**31)), f(), 0)
        if kind == 9:
            # Real names with values no range accepts, and garbage names.
            if r.random() < 0.5:
                name = str(r.choice(self.names)).encode()
                value = float(r.choice([math.nan, math.inf, -math.inf, 1e30, -1e30]))
            else:
                name, value = r.noise(r.integers(0, 17)), f()
            return m.param_set_encode(t(), 1, name, value, int(r.choice([9, 6, 0, 255])))
        if kind == 10:
            return m.set_mode_encode(t(), int(r.integers(0, 256)), int(r.integers(0, 2**32)))
        return r.choice([
            lambda: m.mission_request_list_encode(t(), 1, int(r.choice([0, 1, 2]))),
            lambda: m.mission_request_int_encode(t(), 1, int(r.integers(0, 65536)), 0),
            lambda: m.mission_clear_all_encode(t(), 1, 0),
            lambda: m.mission_set_current_encode(t(), 1, int(r.integers(0, 65536))),
            lambda: m.param_request_read_encode(t(), 1, b"", int(r.integers(-5, 70))),
            lambda: m.timesync_encode(r.integers(0, 2**62), r.integers(0, 2**62)),
            lambda: m.heartbeat_encode(int(r.integers(0, 40)), 8, 0, 0, 4),
        ])()

    def _random_payload_frame(self) -> bytes:
        r = self.rng
        msg_id = int(r.choice(self.msg_ids))
        cls = mavlink2.mavlink_map[msg_id]
        payload = r.noise(r.integers(1, 256))
        header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, int(r.integers(0, 256)), 255, 190,
                             msg_id & 0xFFFF, msg_id >> 16)
        crc = mavlink2.x25crc(header[1:] + payload)
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return header + payload + struct.pack("<H", crc.crc)

    def frame(self) -> bytes:
        r = self.rng
        p = r.random()
        if p < 0.45:
            return bytes(self.semantic().pack(self.mav))
        if p < 0.65:
            b = bytearray(self.semantic().pack(self.mav))
            for _ in range(int(r.integers(1, 4))):
                b[int(r.integers(0, len(b)))] = int(r.integers(0, 256))
            return bytes(b)
        if p < 0.75:
            b = bytes(self.semantic().pack(self.mav))
            return b[: int(r.integers(0, len(b)))]
        if p < 0.88:
            return self._random_payload_frame()
        if p < 0.94:
            return bytes(self.semantic().pack(self.mav, force_mavlink1=True))
        return bytes([0xFD]) + r.noise(r.integers(0, 300))


def test_fuzz_100k_frames_then_fly() -> None:
    m = mission("tiny.yaml")
    specs = param_specs(m, 1)
    worst = {"alt_m": 0.0, "dist_m": 0.0, "speed_mps": 0.0, "nonfinite": 0.0}

    def on_step(st) -> None:  # type: ignore[no-untyped-def]
        p, v = st.pos_ned_m[0], st.vel_ned_mps[0]
        worst["alt_m"] = max(worst["alt_m"], -float(p[2]))
        worst["dist_m"] = max(worst["dist_m"], math.hypot(float(p[0]), float(p[1])))
        worst["speed_mps"] = max(worst["speed_mps"], float(np.linalg.norm(v)))
        worst["nonfinite"] += float(not np.all(np.isfinite(st.pos_ned_m)))

    with served(m, speed=5.0, base_port=0, on_step=on_step) as srv:
        ep = srv.endpoints[0]
        fz = Fuzzer(seed=7, sysid=1, names=[s.name for s in specs])
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent_frames = sent_datagrams = 0
        try:
            while sent_frames < N_FRAMES:
                n = int(fz.rng.integers(1, 5))
                sock.sendto(b"".join(fz.frame() for _ in range(n)), ("127.0.0.1", srv.vehicle_port(0)))
                sent_frames += n
                sent_datagrams += 1
                if sent_datagrams % 1000 == 0:  # pace to the shim, so the kernel drops nothing
                    poll_until(lambda n=sent_datagrams: ep.datagrams_in >= n - 200, 20.0, poll_s=0.002)
            poll_until(lambda: ep.datagrams_in >= sent_datagrams, 20.0)
        finally:
            sock.close()
        veh = srv.vehicles[0]
        v = veh.state
        assert ep.datagrams_in >= sent_datagrams and sent_frames >= N_FRAMES
        assert veh.codec.bad_frames > 10_000 and veh.codec.good_frames > 40_000, (veh.codec.bad_frames, veh.codec.good_frames)
        assert veh.out.ignored_inputs > 1000
        assert not [e for e in srv.events if e.kind == "error"], [e for e in srv.events if e.kind == "error"][:3]
        for s in specs:  # every PARAM_SET carried an impossible value or name: nothing changed
            assert v.params[s.name] == float(s.default), s.name
        assert srv._thread is not None and srv._thread.is_alive()

        async def fly() -> None:
            async with mavsdk_systems(srv.urls()[:1]) as (systems, _):
                system = systems[1]
                act, tel, par = ActionAsync(system), TelemetryAsync(system), ParamAsync(system)
                await par.set_param_int("COM_DL_LOSS_T", 60)
                # The fuzz may have turned streams off (SET_MESSAGE_INTERVAL -1 is legitimate): ask again.
                await tel.set_rate_position(20.0)
                await tel.set_rate_health(2.0)
                await tel.set_rate_in_air(5.0)
                await tel.set_rate_home(1.0)
                if v.armed:  # whatever the fuzz made of it, get it back on the ground first
                    await act.land()
                    await first(tel.subscribe_armed(), lambda a: not a, 60.0)
                await act.hold()  # the fuzz may have left it in LAND or RTL, where PX4 will not arm
                await par.set_param_float("MIS_TAKEOFF_ALT", 3.0)  # MAVSDK keeps set_takeoff_altitude local until it knows PX4
                await wait_armable(tel, 10.0)
                await act.arm()
                await act.takeoff()
                await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.6, 10.0)
                await act.land()
                await first(tel.subscribe_armed(), lambda a: not a, 15.0)

        asyncio.run(fly())
        assert abs(v.alt_above_ground_m()) < 0.1
    gf = m.geofence
    assert worst["nonfinite"] == 0
    assert worst["alt_m"] <= gf.max_alt_m + 2.0 and worst["dist_m"] <= gf.max_radius_m + 3.0, worst
    assert worst["speed_mps"] <= 15.0, worst
