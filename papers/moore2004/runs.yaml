# Runs quoted by papers/moore2004/README.md (python -m experiments.report run NAME).
moore2004: [experiment=moore2004]
moore2004_refined: [experiment=moore2004, experiment.refine_iterations=10]
