"""Host devices for a benchmark script, set before JAX starts.

Imported first by the scripts that split their runs over devices: it reads
``--devices N`` from the command line (default: one per CPU core) and sets
``XLA_FLAGS=--xla_force_host_platform_device_count=N``; an explicit device
count already in ``XLA_FLAGS`` wins. It imports nothing from JAX.
"""

import os


def set_host_devices(argv) -> None:
    n = None
    for i, a in enumerate(argv):
        if a == "--devices" and i + 1 < len(argv):
            n = argv[i + 1]
        elif a.startswith("--devices="):
            n = a.split("=", 1)[1]
    n = n if n is not None else str(os.cpu_count() or 1)
    flags = os.environ.get("XLA_FLAGS", "")
    if n.isdigit() and int(n) >= 1 and "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
