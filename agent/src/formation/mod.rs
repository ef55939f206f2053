//! Anonymous, local, neighbour-relative formation behaviour.
