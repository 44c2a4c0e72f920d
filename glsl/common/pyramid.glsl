// The min/max depth pyramid of a layered image (primary/depth_pyramid.comp builds it; the
// secondary stage's passes read the cluster images' pyramids). Host mirror:
// engine/src/primary/pyramid.rs.
//
// Words [0, PYRAMID_HEADER) hold the word offset of each level (level k at pyramid[k]); level k
// is ceil(w / 2^k) x ceil(h / 2^k) texels, row-major, each the (min, max) depth of the block of
// level 0 it covers as two f16 in one word (min rounded down, max rounded up: a bound stays a
// bound; common/layers.glsl's encoding). An empty block holds (+inf, -inf). The last level is
// 1 x 1: the bound of the whole image.
#ifndef DOFRAY_PYRAMID_GLSL
#define DOFRAY_PYRAMID_GLSL

#define PYRAMID_HEADER 16u
#define PYRAMID_INF uintBitsToFloat(0x7f800000u)

uvec2 pyramid_level_size(uvec2 size, uint level) {
    uvec2 d = uvec2(1u << level) - 1u;
    return (size + d) >> level;
}

// The word offset of level `level` (a macro: GLSL cannot pass a buffer to a function).
#define pyramid_level_offset(buf, level) (buf[level])

#endif
