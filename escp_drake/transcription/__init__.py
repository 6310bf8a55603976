"""The transcription: the discretised dynamics, the LEOCP as a Drake MathematicalProgram, its penalty rows
at and between the knots, and the convex solvers."""
