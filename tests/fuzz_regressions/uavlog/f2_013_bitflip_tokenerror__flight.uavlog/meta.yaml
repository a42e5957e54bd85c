format: posekit-uavlog
version: 1
laser:
  n_beams: 16
  angle_min: -2.0
  angle_max: 2.0
  max_range: 30.0
  mirror_up: {first: 0, last: 1, direction: up, distance: 0.06}
  mirror_down: {first: 14, last: 15, direction: down, distance: 0.06}
  t_body_laser: [0.0, 0.0, 0.1]
world: office
seed: 3
