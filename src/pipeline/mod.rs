//! Pipeline infrastructure: study config, content keys, artifact store, stage runner, audit.
