"""Studies: many seeded trials over grids of settings, run locally or on Ray, into one table (``vsim sweep``).

``spec`` (study files and command-line grids -> conditions), ``parts`` (the samplers and referees a study
names), ``plan`` (trials keyed, the table's columns, batches), ``worker`` (one batch), ``executors``
(in-process, local processes, Ray), ``results`` (the folder: Parquet dataset, manifest), ``engine`` (checks,
resume, runs), ``report`` (summary tables and figures); ``face``, ``sphere``, ``pyramid``: the papers' own
samplers and referees.
"""
