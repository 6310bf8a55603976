"""The model: an embedded system (its manifold, vector fields and control set) and the problem posed on it."""
