"""The ``cpg`` gait generator: sinusoidal central pattern generator + hill climbing."""
