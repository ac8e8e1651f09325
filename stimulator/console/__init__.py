"""The clinician console: ``fes console`` starts the host loop in a process of
its own and serves a local web page that watches and commands it."""
