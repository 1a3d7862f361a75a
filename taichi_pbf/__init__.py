"""taichi-pbf: 2D Position Based Fluids on a Neopixel matrix."""
