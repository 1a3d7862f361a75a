"""Off-screen renderer: arrays in, RGB images and animations out. Knows nothing of Taichi."""
