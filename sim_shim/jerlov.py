"""Jerlov's water types as data: the table the appearance model (sim_shim/appearance.py) forms images from, in a
module of its own so that checking a profile's `[sim] jerlov` (sim_shim/config.py) does not import the renderer
(MuJoCo, OpenCV): every process of the stack loads the profile."""

from __future__ import annotations

# Jerlov (1976), Marine Optics, 2nd ed., Table XXVII: diffuse attenuation K_d of downwelling irradiance (1/m)
# at 450 475 500 | 525 550 575 | 600 625 650 nm, oceanic types I..III and coastal types 1C..7C.
JERLOV_KD: dict[str, tuple[float, ...]] = {
    "I": (0.019, 0.018, 0.027, 0.043, 0.063, 0.089, 0.235, 0.305, 0.360),
    "IA": (0.026, 0.025, 0.032, 0.048, 0.067, 0.094, 0.240, 0.310, 0.370),
    "IB": (0.036, 0.033, 0.042, 0.054, 0.072, 0.099, 0.245, 0.315, 0.375),
    "II": (0.068, 0.062, 0.070, 0.076, 0.089, 0.115, 0.260, 0.335, 0.400),
    "III": (0.135, 0.116, 0.115, 0.116, 0.120, 0.148, 0.295, 0.375, 0.445),
    "1C": (0.250, 0.170, 0.140, 0.130, 0.120, 0.150, 0.300, 0.370, 0.450),
    "3C": (0.390, 0.290, 0.220, 0.200, 0.190, 0.210, 0.330, 0.400, 0.460),
    "5C": (0.560, 0.430, 0.360, 0.310, 0.300, 0.330, 0.400, 0.480, 0.540),
    "7C": (0.890, 0.710, 0.580, 0.490, 0.460, 0.460, 0.480, 0.540, 0.630),
}
JERLOV_TYPES: tuple[str, ...] = tuple(JERLOV_KD)  # clearest first; the index is the position on the range
