// What primary/specular_blocks.comp and primary/tile_classes.comp share: the blocks of the
// layered image that the specular flags are kept for. Host mirror: engine/src/primary/tile_classes.rs.
#ifndef DOFRAY_TILE_CLASSES_GLSL
#define DOFRAY_TILE_CLASSES_GLSL

// Side of a block of the layered image, pixels.
#define SPECULAR_BLOCK 8u

uvec2 specular_block_grid() {
    return (uvec2(LAYER_SIZE) + SPECULAR_BLOCK - 1u) / SPECULAR_BLOCK;
}

#endif
