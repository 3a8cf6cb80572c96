"""The device tests run real-time threads (drive emulators, SYNC, heartbeats, the
Spaceball emulator) in the test process, as ``robocrane servo`` runs its loop:
with the heap frozen (:func:`robocrane.apps.servo.freeze_heap`), so a full
collection of the start-up heap cannot stall every thread for longer than a
heartbeat timeout (60-150 ms measured here without it)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from robocrane.apps.servo import freeze_heap


@pytest.fixture(autouse=True)
def _frozen_heap() -> Iterator[None]:
    freeze_heap()
    yield
