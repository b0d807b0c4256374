"""What every part of savo shares and none owns: durable writes (:mod:`~savo.util.atomic`), optional
dependencies (:mod:`~savo.util.extras`), devices and threads (:mod:`~savo.util.runtime`), result tables
(:mod:`~savo.util.tables`), settings from the environment and ``savo.toml`` (:mod:`~savo.util.settings`) and
the defaults that chain one command into the next (:mod:`~savo.util.defaults`)."""
