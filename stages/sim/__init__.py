"""The embedded ObjectNav simulator: navigability, kinematics, episodes, metrics (plain libraries),
and (to come) scenes, the renderer and the sim stage that wraps them."""
