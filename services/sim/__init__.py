"""Everything simulated: the simulated teacher (its hand, paths and scenes) and, after issue 12's
moves, the MuJoCo world and driver."""
