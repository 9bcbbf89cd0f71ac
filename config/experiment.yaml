# The thesis's contact experiment (4.4).
experiment:
  desired_force: 20 lbf
  approach_speed: 0.5 in/s
  free_motion_time: 15 s
  slide_speed: 0.5 in/s
  slide_time: 8 s
  alpha: 0.02
