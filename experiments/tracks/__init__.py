"""The tracks of ``qcar bench`` and ``qcar dataset``, each a plan of runs on the shared run infrastructure
(:mod:`experiments.infra`): the single-objective sweep (:mod:`.single`), the multi-objective one (:mod:`.mo`), the
amortised-design track (:mod:`.amortised`) and the dataset build (:mod:`.dataset`)."""
