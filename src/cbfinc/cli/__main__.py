"""``python -m cbfinc.cli``: the ``cbfinc`` command."""

from cbfinc.cli.app import console_main

console_main()
