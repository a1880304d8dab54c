//! The SPF U-Net: model, training and evaluation metrics (paper III-C, IV).
