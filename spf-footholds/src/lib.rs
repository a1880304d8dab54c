//! Leg forward kinematics, foot trajectories and foothold detection (paper III-B.1).
