name: study2
description: >-
  Experimental study II (thesis sec. 3.2.2.4, Fig. 3.24): three-lane rural road,
  3.0 m lanes, the ego lane is the middle lane (lane 2), 60 km/h.  Stated by the
  thesis: twelve curves 157 m long of radius 100, 150 or 200 m, each followed by a
  straight of 100 or 200 m; 3.9 km in all.  Assumed (Fig. 3.24 is not available):
  four curves of each radius in the order 100, 150, 200, 100, 150, 200, 200, 100,
  150, 200, 100, 150 m; turns alternate left/right starting with a left turn (the
  heading stays within -45..+90 deg, the road never comes back near itself); six of
  the following straights are 100 m and six 200 m in the order 100, 200, 100, 200,
  200, 100, 200, 100, 100, 200, 200, 100; a 216 m lead-in straight before the first
  curve makes the total exactly 3900 m; curvature steps at the junctions (no
  clothoids); no shoulders.
lane_width_m: 3.0
lanes: 3
ego_lane: 2
speed_kmh: 60
start: {x_m: 0, y_m: 0, heading_deg: 0}
segments:
  - {type: straight, length_m: 216, note: lead-in}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 100}
  - {type: arc, length_m: 157, radius_m: 150, turn: right}
  - {type: straight, length_m: 200}
  - {type: arc, length_m: 157, radius_m: 200, turn: left}
  - {type: straight, length_m: 100}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 200}
  - {type: arc, length_m: 157, radius_m: 150, turn: left}
  - {type: straight, length_m: 200}
  - {type: arc, length_m: 157, radius_m: 200, turn: right}
  - {type: straight, length_m: 100}
  - {type: arc, length_m: 157, radius_m: 200, turn: left}
  - {type: straight, length_m: 200}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 100}
  - {type: arc, length_m: 157, radius_m: 150, turn: left}
  - {type: straight, length_m: 100}
  - {type: arc, length_m: 157, radius_m: 200, turn: right}
  - {type: straight, length_m: 200}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 200}
  - {type: arc, length_m: 157, radius_m: 150, turn: right}
  - {type: straight, length_m: 100}
