"""The Blender adapter: reads scenes into solver arrays (extract) and writes results back
(write); :mod:`.bake` ties them to the solver for the operator and the command line."""
