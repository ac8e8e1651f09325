"""Muscle plant models: the Giat/Mizrahi musculotendon model with metabolic
fatigue (seed chapter 3) and the Ding et al. 2003 force-fatigue model, behind
one interface (``sim.plant.base.MusclePlant``)."""
