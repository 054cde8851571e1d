"""The batched engine: B worlds of N robots as arrays, one compiled source per stage.

world (unicycles, collisions, contacts) <- structure (virtual structure, nodes) <- assignment
(Algorithm 1) <- observations, rewards <- simulation (one step in the documented order).
"""
