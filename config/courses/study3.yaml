name: study3
description: >-
  Experimental study III (thesis sec. 3.3.2.4, Fig. 3.36): two-lane rural road,
  3.15 m lanes, 0.6 m shoulders, 40 km/h, left-hand (Japanese) traffic with oncoming
  vehicles, so the ego lane is the LEFT lane (lane 1).  Stated by the thesis: 24 km
  in six parts; part 3 is a 4 km straight without curves; all other parts are
  identical, each made of prolonged straights and four curves of radius 100 m;
  guidance is on in part 5 only (treatment session), parts 4 and 5 are the "before"
  and "during" sections.  Assumed (Fig. 3.36 is not available): every part is 4 km
  long (5 x 4 km + the 4 km part 3 = 24 km, about 36 min at 40 km/h, matching the
  stated session length); each curve is 157 m long (a 90 deg turn, as study II's
  100 m curves); the curves of a part turn left, right, right, left (the heading
  stays within -90..+90 deg and each part ends at the lateral position where it
  started); the straights of a part are 672, 700, 650, 700 and 650 m; curvature
  steps at the junctions (no clothoids); a 0.6 m shoulder on both sides.
  Parts: part1..part6 start at 0, 4000, 8000, 12000, 16000, 20000 m.
lane_width_m: 3.15
lanes: 2
ego_lane: 1
shoulder_left_m: 0.6
shoulder_right_m: 0.6
speed_kmh: 40
start: {x_m: 0, y_m: 0, heading_deg: 0}
segments:
  - {type: straight, length_m: 672, note: "part 1 starts at 0 m"}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 650}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 650}
  - {type: straight, length_m: 672, note: "part 2 starts at 4000 m"}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 650}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 650}
  - {type: straight, length_m: 4000, note: "part 3 (8000-12000 m): 4 km straight, no curves"}
  - {type: straight, length_m: 672, note: "part 4 starts at 12000 m"}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 650}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 650}
  - {type: straight, length_m: 672, note: "part 5 starts at 16000 m"}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 650}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 650}
  - {type: straight, length_m: 672, note: "part 6 starts at 20000 m"}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 650}
  - {type: arc, length_m: 157, radius_m: 100, turn: right}
  - {type: straight, length_m: 700}
  - {type: arc, length_m: 157, radius_m: 100, turn: left}
  - {type: straight, length_m: 650}
parts:
  - {name: part1, start_m: 0}
  - {name: part2, start_m: 4000}
  - {name: part3, start_m: 8000}
  - {name: part4, start_m: 12000}
  - {name: part5, start_m: 16000}
  - {name: part6, start_m: 20000}
