"""Free ports for a SITL run's per-vehicle ground-station endpoints."""

from __future__ import annotations

import socket

import numpy as np


def free_endpoint_base(stride: int, kind: int = socket.SOCK_DGRAM) -> int:
    """A base port whose six per-vehicle ports (base + stride * k, k = 0..6) are free now."""
    rng = np.random.default_rng()
    for _ in range(100):
        base = int(rng.integers(20000, 60000))
        socks = []
        try:
            for k in range(7):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind(("127.0.0.1", base + stride * k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free run of six ports")
