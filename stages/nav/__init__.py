"""Navigation: paths by fast marching on the mapper's navigable map, a path follower producing
(v, w, pitch rate) at the nav rate, and a discrete-action executor for the synchronous baselines."""
