/* Random numbers for paths. A path's generator is seeded from (seed, pixel,
 * sample index) alone, so a path is a pure function of those three numbers:
 * rendering is independent of thread count and scheduling, and the adjoint
 * pass can replay any path exactly (DESIGN.md, "one walker"). */
#ifndef PBDR_CORE_RNG_H
#define PBDR_CORE_RNG_H

#include <stdint.h>

typedef struct rng { uint64_t state, inc; } rng;

static inline uint64_t splitmix64(uint64_t x)
{
    x += 0x9e3779b97f4a7c15ull;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
    return x ^ (x >> 31);
}

/* PCG32 (O'Neill 2014): small state, good statistics, cheap to seed. */
static inline uint32_t rng_next_u32(rng *r)
{
    uint64_t old = r->state;
    r->state = old * 6364136223846793005ull + r->inc;
    uint32_t xorshifted = (uint32_t)(((old >> 18u) ^ old) >> 27u);
    uint32_t rot = (uint32_t)(old >> 59u);
    return (xorshifted >> rot) | (xorshifted << ((-rot) & 31));
}

static inline rng rng_seed(uint64_t seed, uint64_t stream)
{
    rng r;
    r.state = 0;
    r.inc = (splitmix64(stream) << 1u) | 1u;
    rng_next_u32(&r);
    r.state += splitmix64(seed);
    rng_next_u32(&r);
    return r;
}

/* The generator of one camera path. */
static inline rng rng_for_path(uint64_t seed, uint64_t pixel, uint64_t sample)
{
    return rng_seed(splitmix64(seed ^ splitmix64(pixel)) + sample, splitmix64(pixel * 0x2545f4914f6cdd1dull + seed));
}

/* Uniform float in [0, 1). */
static inline float rng_next(rng *r)
{
    return (float)(rng_next_u32(r) >> 8) * 0x1p-24f;
}

#endif
