"""Tables of actuator commands: `controls` (the per-trial table `smnet ingest` matches to FEA
files), `reader` (the tables `smnet reproduce` takes, incl. the long layout invert writes),
`writer` (`smnet invert`'s CSV, long or wide)."""
