//! Writing a scene for other renderers, to check the reference tracer independently.
