"""Fitting the MobileBody foot-up model to a 10 s trial at 100 Hz (target <= 1 s), beside Plug-in-Gait."""

from __future__ import annotations

from _timing import seconds

from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.footup import footup
from mobilebody.synthetic import generate


def main():
    session = generate(0, strides=10)
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    footup(session.walk, p, static=session.static)
    best = seconds(lambda: footup(session.walk, p, static=session.static), repeat=5)
    pig = seconds(lambda: plug_in_gait(session.walk, p), repeat=5)
    print(f"{session.walk.n_frames} frames ({session.walk.duration:.1f} s at {session.walk.rate:g} Hz): "
          f"MobileBody fit {best:.3f} s (target <= 1 s), Plug-in-Gait {pig:.3f} s")


if __name__ == "__main__":
    main()
