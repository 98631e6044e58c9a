"""What every robot-side stage shares, sim and agent alike: pose, command, limits, camera, the
navigability grid, and the typed messages of the channels between them.

The agent's stages import from here, never from `stages/sim/` (the privileged simulator): what
they know of the world comes through channels.
"""
