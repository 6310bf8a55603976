"""The SCP engine: GuSTO iterating the LEOCPs, its trust region, parameters, result and coarse start."""
