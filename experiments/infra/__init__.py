"""One run infrastructure for every long job of ``qcar`` (the single-objective sweep, the MO track, the amortised
track, the dataset build, the front computation): labels, atomic records and damage detection, the output-folder
lock, the worker pool and Dask, signals and exit statuses, progress bars, seeds and the environment record."""
