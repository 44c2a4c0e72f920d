// Lens and pixel samples: a counter-based hash of (pixel, sample, dimension, seed), so that a
// render is bit-for-bit repeatable and both tracers draw exactly the same rays.
#ifndef DOFRAY_SAMPLING_GLSL
#define DOFRAY_SAMPLING_GLSL

const float PI = 3.14159265358979;

// A 32-bit integer finaliser with good avalanche (xorshift-multiply, 2 rounds).
uint mix32(uint x) {
    x ^= x >> 16;
    x *= 0x21f0aaadu;
    x ^= x >> 15;
    x *= 0xd35a2d97u;
    x ^= x >> 15;
    return x;
}

uint hash4(uint a, uint b, uint c, uint d) {
    uint h = mix32(d ^ 0x9e3779b9u);
    h = mix32(h ^ a);
    h = mix32(h ^ b);
    h = mix32(h ^ c);
    return h;
}

// [0, 1) with 24 bits.
float to_unit(uint h) {
    return float(h >> 8) * (1.0 / 16777216.0);
}

// a / b and a % b for b > 0, exact for a < 2^24, without integer division (which CPU devices
// run lane by lane): a float quotient, corrected by one step each way for its rounding.
uint udiv_small(uint a, uint b) {
    uint q = uint(float(a) / float(b));
    if (q * b > a) q -= 1u;
    else if ((q + 1u) * b <= a) q += 1u;
    return q;
}

// A pseudo-random permutation of [0, n) keyed by `key`: a bijection on the enclosing power of
// two, cycle-walked until the value falls inside [0, n). Each walk step lands inside with
// probability over one half; the cap only guards against a broken key.
uint permute(uint i, uint n, uint key) {
    if (n <= 1u) return 0u;
    uint mask = n - 1u;
    mask |= mask >> 1; mask |= mask >> 2; mask |= mask >> 4; mask |= mask >> 8; mask |= mask >> 16;
    for (uint step = 0u; step < 64u; ++step) {
        i ^= key & mask;
        i = (i * 0x9e3779b1u) & mask;   // odd multiplier: bijective mod 2^k
        i ^= (i >> 3) & mask;           // xorshift: bijective
        i = (i + (key >> 16)) & mask;
        i = (i * 0x85ebca6bu) & mask;
        if (i < n) return i;
    }
    return i - udiv_small(i, n) * n;
}

// The strata of one pixel's samples in one use (`dim`: lens or pixel): n samples on an
// m x ceil(n/m) grid (m = floor(sqrt(n))), shuffled by a permutation keyed per pixel and use.
// Square counts (16, 36, 100, 1024) fill every stratum exactly once. Made once per pixel: what
// does not depend on the sample is not recomputed for each.
struct Strata {
    uint pixel, dim, seed;
    uint n, m, rows;
    uint key;
};

Strata pixel_strata(uint pixel, uint n, uint dim, uint seed) {
    Strata st;
    st.pixel = pixel;
    st.dim = dim;
    st.seed = seed;
    st.n = n;
    st.m = max(1u, uint(floor(sqrt(float(n)) + 1e-4)));
    st.rows = udiv_small(n + st.m - 1u, st.m);
    st.key = hash4(pixel, 0xffffffffu, dim, seed);
    return st;
}

// Sample s of the strata: its stratum, jittered.
vec2 stratified_sample(Strata st, uint s) {
    uint j = permute(s, st.n, st.key);
    uint cy = udiv_small(j, st.m);
    uint cx = j - cy * st.m;
    float jx = to_unit(hash4(st.pixel, s, st.dim + 1u, st.seed));
    float jy = to_unit(hash4(st.pixel, s, st.dim + 2u, st.seed));
    return vec2((float(cx) + jx) / float(st.m), (float(cy) + jy) / float(st.rows));
}

// Shirley and Chiu's concentric map from the unit square to the unit disk.
vec2 concentric_disk(vec2 u) {
    vec2 a = 2.0 * u - 1.0;
    if (a.x == 0.0 && a.y == 0.0) return vec2(0.0);
    float r, phi;
    if (abs(a.x) > abs(a.y)) {
        r = a.x;
        phi = (PI / 4.0) * (a.y / a.x);
    } else {
        r = a.y;
        phi = (PI / 2.0) - (PI / 4.0) * (a.x / a.y);
    }
    return r * vec2(cos(phi), sin(phi));
}

#define DIM_LENS 0u
#define DIM_PIXEL 8u

#endif
