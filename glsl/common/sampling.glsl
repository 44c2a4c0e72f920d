// The counter-based hash each pixel draws its lens samples' pattern, angle and shift by (the
// samples themselves are the lens table's, engine/src/lens_table.rs, whose host code hashes the
// same way): a render is bit-for-bit repeatable and both tracers draw exactly the same rays.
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

#endif
