// Private: deterministic value noise and fractal sums for procedural skin and backgrounds.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

namespace facemvs::synth_internal {

inline uint32_t Hash(int x, int y, int z, uint32_t seed) {
  uint32_t h = seed * 0x9E3779B1u;
  h ^= static_cast<uint32_t>(x) * 0x85EBCA77u;
  h = (h << 13) | (h >> 19);
  h ^= static_cast<uint32_t>(y) * 0xC2B2AE3Du;
  h = (h << 13) | (h >> 19);
  h ^= static_cast<uint32_t>(z) * 0x27D4EB2Fu;
  h ^= h >> 15;
  h *= 0x2C1B3C6Du;
  h ^= h >> 12;
  h *= 0x297A2D39u;
  h ^= h >> 15;
  return h;
}

inline float Lattice(int x, int y, int z, uint32_t seed) {
  return static_cast<float>(Hash(x, y, z, seed) & 0xFFFFFF) / static_cast<float>(0xFFFFFF);
}

// Smoothly interpolated lattice noise in [0, 1].
inline float ValueNoise(const Eigen::Vector3f& p, uint32_t seed) {
  const float fx = std::floor(p.x()), fy = std::floor(p.y()), fz = std::floor(p.z());
  const int x = static_cast<int>(fx), y = static_cast<int>(fy), z = static_cast<int>(fz);
  const auto smooth = [](float t) { return t * t * t * (t * (t * 6 - 15) + 10); };
  const float u = smooth(p.x() - fx), v = smooth(p.y() - fy), w = smooth(p.z() - fz);
  const auto lerp = [](float a, float b, float t) { return a + (b - a) * t; };
  const float c00 = lerp(Lattice(x, y, z, seed), Lattice(x + 1, y, z, seed), u);
  const float c10 = lerp(Lattice(x, y + 1, z, seed), Lattice(x + 1, y + 1, z, seed), u);
  const float c01 = lerp(Lattice(x, y, z + 1, seed), Lattice(x + 1, y, z + 1, seed), u);
  const float c11 = lerp(Lattice(x, y + 1, z + 1, seed), Lattice(x + 1, y + 1, z + 1, seed), u);
  return lerp(lerp(c00, c10, v), lerp(c01, c11, v), w);
}

// Fractal sum of `octaves` noises, the finest at `frequency` * 2^(octaves-1); in [0, 1].
inline float Fbm(const Eigen::Vector3f& p, float frequency, int octaves, uint32_t seed) {
  float sum = 0, norm = 0, amplitude = 1, f = frequency;
  for (int o = 0; o < octaves; ++o) {
    sum += amplitude * ValueNoise(p * f, seed + 131u * o);
    norm += amplitude;
    amplitude *= 0.6f;
    f *= 2.0f;
  }
  return sum / norm;
}

}  // namespace facemvs::synth_internal
