"""The benchmark protocols, each read top to bottom: ``train`` (one run), ``evaluate`` (a run
again, under other conditions), ``compare`` (every method on one task), ``paper`` (the paper's
Sec. 4) and ``suite`` (every task: the leaderboard).

They stand on the shared toolkit of ``experiments``: ``runs`` (run directories, reuse, the
worker pool), ``report`` (report assembly), ``evaluate`` (fixed evaluation states and
metrics), ``recording``, ``plots`` and ``stats``, none of which imports a protocol.
"""
