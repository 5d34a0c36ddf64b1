// From a nominal continuum rate to a per-step probability (derivations in docs/model.md).
//   comminution: survival of an eligible cell decays at rate b = k_b |gdot|:
//       calibrated p = 1 - exp(-b dt)          literal p = b dt
//   segregation: a dilute intruder on the brick-wall pairing moves 2p/(2-p) dz per step,
//       so with c = rate dt:   calibrated p = 2c / (2 + c)  (c <= 2)    literal p = c  (c <= 1)
//   mixing: a tagged cell is a persistent walk with diffusivity p/(1-p) dz^2/dt,
//       so with lam = D dt / dz^2:   calibrated p = lam / (1 + lam)    literal p = lam  (lam <= 1)
#pragma once

#include "params.hpp"

#include <cmath>

namespace grainca {

inline double breakage_probability(double b_dt, Conversion c) {
    return c == Conversion::calibrated ? -std::expm1(-b_dt) : b_dt;
}

inline double segregation_probability(double c, Conversion conv) {
    return conv == Conversion::calibrated ? 2.0 * c / (2.0 + c) : c;
}
// The largest c each conversion can represent as a probability.
inline double segregation_c_limit(Conversion conv) { return conv == Conversion::calibrated ? 2.0 : 1.0; }

inline double mixing_probability(double lam, Conversion c) {
    return c == Conversion::calibrated ? lam / (1.0 + lam) : lam;
}

}  // namespace grainca
