//! Camera models, LiDAR range images and support-surface ray casting (paper III-B.3, III-C).
