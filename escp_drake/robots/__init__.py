"""Robots and scenes: the arm and the free flyer in their scenes, collision geometry and signed distances,
and the roadmap that draws their initial guesses."""
