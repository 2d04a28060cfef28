"""kdpar's oracles: one module per oracle type (``function``, ``analytic``, ...)."""
