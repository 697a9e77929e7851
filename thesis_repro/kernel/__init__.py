"""The DEM kernel: contact model, packing state, the Lees-Edwards minimum image, neighbour lists, forces and integrators (numba; no scipy.sparse, no files)."""
