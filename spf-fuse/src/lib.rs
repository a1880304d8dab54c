//! Output fusion of range and mask into the filtered point cloud (paper eq. 3).
