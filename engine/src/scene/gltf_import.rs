//! glTF import (placeholder until written).
