name: study1
description: >-
  Experimental study I (thesis sec. 3.1.2.4, Fig. 3.4): two-lane expressway, 3.6 m
  lanes, an emergency lane on the left, 60 km/h, left-hand (Japanese) traffic.  The
  ego lane is the LEFT lane (lane 1); in the critical event the driver changes to the
  right lane (lane 2) to pass a lead vehicle that brakes at 7 m/s^2 100 m ahead.
  Stated by the thesis: curves 314 m long of radius 200 or 300 m; 11.6 km in all, of
  which the main section is 10 km, followed by the critical-event section.
  Assumed (Fig. 3.4 is not available): eight curves in the main section, four of
  radius 200 m (90 deg each) and four of 300 m (60 deg each), in the order L200,
  R300, R200, L300, R300, L200, L300, R200, so the heading stays within -60..+90 deg
  and the road never comes back near itself; curvature steps at the straight/curve
  junctions (no clothoids; the thesis names a single junction point); straights of
  600, 900, 700, 1000, 800, 900, 700, 1000 and 888 m so that the main section is
  exactly 10000 m; the critical-event section is a 1600 m straight (the event can
  happen anywhere on it); the emergency lane is 2.5 m wide; no right shoulder.
  Parts: main (0-10000 m) and critical_event (10000-11600 m).
lane_width_m: 3.6
lanes: 2
ego_lane: 1
shoulder_left_m: 2.5
speed_kmh: 60
start: {x_m: 0, y_m: 0, heading_deg: 0}
segments:
  - {type: straight, length_m: 600}
  - {type: arc, length_m: 314, radius_m: 200, turn: left}
  - {type: straight, length_m: 900}
  - {type: arc, length_m: 314, radius_m: 300, turn: right}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 314, radius_m: 200, turn: right}
  - {type: straight, length_m: 1000}
  - {type: arc, length_m: 314, radius_m: 300, turn: left}
  - {type: straight, length_m: 800}
  - {type: arc, length_m: 314, radius_m: 300, turn: right}
  - {type: straight, length_m: 900}
  - {type: arc, length_m: 314, radius_m: 200, turn: left}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 314, radius_m: 300, turn: left}
  - {type: straight, length_m: 1000}
  - {type: arc, length_m: 314, radius_m: 200, turn: right}
  - {type: straight, length_m: 888, note: "end of the main section at 10000 m"}
  - {type: straight, length_m: 1600, note: "critical-event section"}
parts:
  - {name: main, start_m: 0}
  - {name: critical_event, start_m: 10000}
