// Gravity of the world that the databases and the sensors live in (world
// Y-up, m/s^2): the one definition. The Python package reads it from
// sparsemocap._core.GRAVITY (virtual sensors, the manifest a database is
// written with); the acceleration model and the pose solver use it, and the
// Reconstructor refuses a database whose manifest states another gravity.
#pragma once

namespace sparsemocap {

inline constexpr double kGravity[3] = {0.0, -9.81, 0.0};

}  // namespace sparsemocap
