"""Fitting the MobileBody foot-up model (hip-centre fusion, closure twist, knee coupling split frame by frame) to
10 s and 60 s walks at 100 Hz, in frames per second (issue 21's floor: 10,000), beside Plug-in-Gait."""

from __future__ import annotations

from _timing import seconds

from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.footup import footup
from mobilebody.synthetic import generate


def main():
    for strides in (10, 55):
        session = generate(0, strides=strides)
        p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        footup(session.walk, p, static=session.static)
        best = seconds(lambda: footup(session.walk, p, static=session.static), repeat=5)
        pig = seconds(lambda: plug_in_gait(session.walk, p), repeat=5)
        frames = session.walk.n_frames
        print(f"{frames} frames ({session.walk.duration:.1f} s at {session.walk.rate:g} Hz): MobileBody fit "
              f"{best:.3f} s = {frames / best:,.0f} frames/s (floor 10,000), Plug-in-Gait {pig:.3f} s = "
              f"{frames / pig:,.0f} frames/s; MobileBody costs {best / pig:.0f}x Plug-in-Gait")


if __name__ == "__main__":
    main()
