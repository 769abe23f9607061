"""The bus: ``base`` (the ``Bus`` protocol, no Zenoh), ``memory`` (the fake), ``zenoh`` (real
Zenoh) and ``zenoh_config`` (loopback-only, no-multicast session configs)."""
