# Runs quoted by papers/uwb/README.md (python -m experiments.report run NAME).
uwb_librsf_dev: [experiment=uwb, dataset=librsf, split=dev]
uwb_lias_dev: [experiment=uwb, dataset=lias, split=dev]
uwb_lias_eval: [experiment=uwb, dataset=lias, split=eval]
uwb_librsf_eval: [experiment=uwb, dataset=librsf, split=eval]
