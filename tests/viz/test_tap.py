"""The viewer's tap: what the loop publishes is what another process reads; the live view."""

from __future__ import annotations

import re
import urllib.request

import numpy as np

import urdf
from app.live_view import start_viewer
from realtime.tap import StateTap, TapReader
from robots.prosthesis.parameters import NOMINAL, X_INITIAL


def test_reader_sees_the_latest_state_whole():
    """A reader sees None before the first publish, then the last (t, q, r) exactly."""
    tap = StateTap(3)
    try:
        reader = TapReader(tap.path, 3)
        assert reader.latest() is None
        rng = np.random.default_rng(3)
        for k in range(50):
            q, r = rng.normal(size=3), rng.normal(size=3)
            tap.publish(k * 1e-3, q, r)
        t, q_read, r_read = reader.latest()
        assert t == 49e-3
        np.testing.assert_array_equal(q_read, q)
        np.testing.assert_array_equal(r_read, r)
    finally:
        tap.close()


def test_live_viewer_serves_on_loopback_and_ends_with_its_parent():
    """The viewer process serves Meshcat on 127.0.0.1, and exits when its stdin closes."""
    tap = StateTap(3)
    try:
        tap.publish(0.0, X_INITIAL[:3], X_INITIAL[:3])
        process, line = start_viewer(
            str(urdf.path("prosthesis")),
            tap.path,
            X_INITIAL[:3],
            plane_height=-NOMINAL.S_z,
            belt_speed=1.1,
        )
        try:
            url = re.fullmatch(r"Meshcat viewer: (http://127\.0\.0\.1:\d+/static/)", line)
            assert url is not None, line
            with urllib.request.urlopen(url.group(1), timeout=10) as response:
                assert b"<title>MeshCat</title>" in response.read()
        finally:
            process.stdin.close()
            assert process.wait(timeout=30) == 0
    finally:
        tap.close()
