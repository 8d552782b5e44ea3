"""``swarm bench``: the paper's experiments (methods x scenes x seeds) as one resumable
command that writes tables (Markdown, CSV) and figures (PNG). See docs/results.md.

Modules: ``plan`` (what runs), ``runner`` (worker processes), ``tables``, ``plots``,
``cases`` (matching cases), ``suite`` (:func:`run_bench`, the library twin of the
command) and ``cli`` (argument parsing).
"""
