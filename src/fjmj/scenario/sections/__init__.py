"""The scenario sections that need a parser of their own, one module per TOML table.

The other sections are one dataclass (``[plant]``, ``[run]``, ``[record]``, ``[metrics]`` in
`fjmj.scenario.model`, ``[model_error]``'s `ModelErrorSpec`) or one variant of a registry
(``[reference]``, ``[constraints]``), read by `fjmj.scenario.fields` from the fields.
"""
