"""Generation time of one synthetic subject (static 2 s + 10 s walk, dynamics at 1 kHz), target < 2 s."""

from __future__ import annotations

import time

from mobilebody.synthetic import generate


def main():
    generate(0, strides=2)                         # warm-up (imports)
    times = []
    for seed in range(5):
        start = time.perf_counter()
        session = generate(seed, strides=10)
        times.append(time.perf_counter() - start)
        assert session.walk.duration >= 10.0
    print(f"one subject, static + {session.walk.duration:.1f} s walk: best {min(times):.3f} s, worst "
          f"{max(times):.3f} s (target < 2 s)")


if __name__ == "__main__":
    main()
