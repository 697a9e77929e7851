"""What is done to a packing: preparation by compression, relaxation to force balance, step strain and athermal quasistatic shear."""
