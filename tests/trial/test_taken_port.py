"""Base port 0 takes the OS's free ports, but a port is only free until someone binds it: a
trial beside this one (CI runs two at once) may take a ground-station port between the
vehicles' start and MAVSDK's bind (CI saw `BIND_ERROR` on vehicle 4 once in 600 tests). Here
the race is made certain: a socket takes vehicle 2's port right after the vehicles started.
The trial listens on another port, tells the vehicle, and flies the whole mission."""

from __future__ import annotations

import asyncio
import logging
import math
import socket
from pathlib import Path

import pytest

from fieldbci.api import Trial, TrialResult
from fieldbci.trial import vehicles as vehicles_mod

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
TAKEN_K = 2


def test_a_taken_ground_station_port_moves_the_link_and_the_trial_flies(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken: list[int] = []
    start = vehicles_mod.SitlVehiclesProcess.start

    def start_then_take(self: vehicles_mod.SitlVehiclesProcess) -> None:
        start(self)
        port = int(self.urls()[TAKEN_K].rpartition(":")[2])
        squatter.bind(("127.0.0.1", port))  # before the trial's MAVSDK binds it
        taken.append(port)

    monkeypatch.setattr(vehicles_mod.SitlVehiclesProcess, "start", start_then_take)
    caplog.set_level(logging.INFO, logger="fieldbci.trial.trial")

    async def main() -> tuple[TrialResult, str]:
        async with Trial(MISSIONS / "tiny.yaml", policy="expert", speed=math.inf,
                         log_path=tmp_path / "taken.mcap", base_port=0) as trial:
            url = trial._links[TAKEN_K].url
            return await trial.run(), url

    try:
        result, url = asyncio.run(main())
        squatter.setblocking(False)
        stray = 0
        while True:
            try:
                squatter.recv(65535)
            except BlockingIOError:
                break
            stray += 1
    finally:
        squatter.close()
    assert len(taken) == 1
    assert url != f"udpin://127.0.0.1:{taken[0]}" and url.startswith("udpin://127.0.0.1:")
    assert result.completed and not result.failures, result.summary()
    assert result.landed == {0: True, 1: True, 2: True, 3: True}
    moved = [r.getMessage() for r in caplog.records if "was taken" in r.getMessage()]
    assert moved == [f"vehicle {TAKEN_K}: udpin://127.0.0.1:{taken[0]} was taken; listening on port "
                     f"{url.rpartition(':')[2]} instead"]
    # The vehicle sent to the old port only until it was told: a few datagrams of its first
    # fraction of a second, not the flight's telemetry (thousands).
    assert stray < 200, stray
