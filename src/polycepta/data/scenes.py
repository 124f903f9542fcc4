"""Named synthetic scenes built on :mod:`polycepta.data.synthetic`.

:func:`people_crossing_scenario` is the scene of ``polycepta demo``: people of distinct
appearance whose paths cross, the far one hidden behind the near one, half of the pairs
turning back where they meet. It is made so that appearance matters the way it does in real
footage, without tuning anything in the tracker:

- person-shaped figures in street-like colours on a grey ground (``figure="person"``), so
  that the shipped person-ReID backbone separates different people as it does on real crops;
  on the striped blocks of :func:`polycepta.data.synthetic.crossing_scenario` every pair of
  objects looks alike to it (cosine ~0.6 between different objects, ~0.2 on MOT16-09);
- a 10 fps camera (PETS09-S2L1 records at 7 fps): people move far between frames, so the
  Kalman filter's guess is rough and the tracker gives appearance its larger weight;
- detections lost only on the frames where the pair overlaps, so each person is seen again
  while the two are still close together: the tracker must choose who is who, and only the
  appearance can tell when they turned back;
- two occluding crossings: one person walks slowly right in front of another, who stays
  detected with the lower half of the box covered, so for several frames that person's crops
  show the one in front: a moving average learns them, an update that reads the crop's
  coverage need not (issue 25).
"""

from __future__ import annotations

import dataclasses

from polycepta.data.synthetic import SyntheticConfig, crossing_scenario


def people_crossing_scenario(seed: int = 0, name: str | None = None, n_frames: int = 300):
    """12 crossing pairs (one every 2 s) of distinct-looking people at 10 fps, half of them
    turning back at the meeting point, and 2 occluding crossings; clean detections (no false
    positives, 2 % misses, 70 % misses on the frame before, of and after a meeting)."""
    config: SyntheticConfig = dataclasses.replace(
        crossing_scenario(seed),
        n_frames=n_frames,
        frame_rate=10.0,
        speed=12.0,  # px per frame: the 6 px of crossing_scenario at 25 fps would be 15
        speed_std=1.0,
        accel_std=0.06,
        fp_rate=0.0,
        det_noise_std=0.02,
        miss_rate=0.02,
        crossing_window=1,
        occluding_crossings=2,
        figure="person",
        background_saturation=0.2,
    )
    return dataclasses.replace(config, name=name or f"SYN-PEOPLE-{seed}")
