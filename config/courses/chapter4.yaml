name: chapter4
description: >-
  Course of the numerical study in thesis chapter 4 (sec. 4.3.1.3, Fig. 4.7): a
  1000 m straight, then a curve of radius 200 m; lane width 3.6 m; 60 km/h; the
  centreline of the lane is the target trajectory.  The thesis gives nothing more, so
  these are assumptions: the curve turns LEFT and is 500 m long (2.5 rad, about
  143 deg, 30 s at 60 km/h, long enough to reach the steady state); the curve joins
  both straights with a curvature step and no clothoid, as in the thesis model; a
  300 m straight follows the curve so that leaving the curve can be analysed; the
  road has two lanes and the ego lane is the left one (as in study I); no shoulders.
  Total length 1800 m.
lane_width_m: 3.6
lanes: 2
ego_lane: 1
speed_kmh: 60
start: {x_m: 0, y_m: 0, heading_deg: 0}
segments:
  - {type: straight, length_m: 1000, note: "torque-pulse perturbation happens here"}
  - {type: arc, length_m: 500, radius_m: 200, turn: left}
  - {type: straight, length_m: 300}
