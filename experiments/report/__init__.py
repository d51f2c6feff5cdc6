"""Reports of ``qcar bench`` output folders, built only from their files: the single-objective report
(:mod:`.single`: statistics, tables, figures, the problems' design tables), the multi-objective one (:mod:`.mo`),
the amortised track's section (:mod:`.amortised`) and the IOHprofiler export (:mod:`.ioh`)."""
