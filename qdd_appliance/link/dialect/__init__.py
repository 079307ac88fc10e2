"""The appliance's MAVLink dialect: ``qdd.xml`` and the module generated from it.

- ``qdd.xml``: the definitions (``common.xml`` plus the QDD_* messages, enums and
  commands in the private id range 59900-59999);
- ``qdd``: the Python module pymavlink's mavgen generates from it (committed;
  do not edit, run ``regenerate``);
- ``regenerate``: regenerates ``qdd`` reproducibly.
"""
