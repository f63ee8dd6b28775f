"""What every command shares with the process it runs in: Ctrl-C and SIGTERM (``interrupts``), output
files and folders written whole or not at all (``outputs``), the progress bar (``progress``), strict JSON
(``strict_json``) and the memory a simulation needs against the memory available (``resources``).

Nothing is imported here: ``_jit`` and the command line import ``interrupts`` before numpy is loaded.
"""
