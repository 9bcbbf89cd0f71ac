# The Schilling Titan II (thesis appendix A): 6 DOF, reach 76.3 in.
arm:
  name: arm0                 # zenoh keys are titan/<name>/...
  geometry:
    base_height: 0.35 m
    shoulder_offset: 0.15 m
    upper_arm: 0.75 m
    forearm: 0.70 m
    wrist_link: 0.12 m
    tool_length: 0.22 m      # wrist yaw axis to the JR3 / roller contact point
  # Ranges of motion (appendix A.3): waist 270 deg, shoulder 120, elbow 270, wrist pitch 180,
  # wrist yaw 180, wrist rotate 270 (slaved).
  joints:
    - {name: waist_yaw,      lower: -135 deg, upper: 135 deg, max_velocity: 30 deg/s, max_torque: 2500 N*m}
    - {name: shoulder_pitch, lower: -20 deg,  upper: 100 deg, max_velocity: 30 deg/s, max_torque: 3000 N*m}
    - {name: elbow_pitch,    lower: -135 deg, upper: 135 deg, max_velocity: 30 deg/s, max_torque: 2000 N*m}
    - {name: wrist_pitch,    lower: -90 deg,  upper: 90 deg,  max_velocity: 45 deg/s, max_torque: 200 N*m}
    - {name: wrist_yaw,      lower: -90 deg,  upper: 90 deg,  max_velocity: 45 deg/s, max_torque: 150 N*m}
    - {name: wrist_rotate,   lower: -135 deg, upper: 135 deg, max_velocity: 330 deg/s, max_torque: 100 N*m}
  # Which servo processor drives which joints, in frame order. A node drives one or two joints, one
  # E2E-protected frame per direction and cycle: three nodes of two keep the bus within 60 % at 500 Hz
  # with counter and CRC (the original controller had two dual C30 modules; see README "bus").
  nodes:
    - {node_id: 1, joints: [waist_yaw, shoulder_pitch]}
    - {node_id: 2, joints: [elbow_pitch, wrist_pitch]}
    - {node_id: 3, joints: [wrist_yaw, wrist_rotate]}
  heartbeat_period: 100 ms
  heartbeat_timeout: 300 ms
  command_timeout: 100 ms
  # Torque based: velocity feedback (TPDO2) every N-th SYNC; 0 = none, the driver differences positions.
  # At 50 Hz every SYNC costs 7 % of the bus; at 500 Hz only 0 fits the 60 % budget (titan bus-budget).
  velocity_divisor: 1
