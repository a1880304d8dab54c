//! Sparse foothold grid and tiled Gaussian-process support surface (paper III-B.2).
