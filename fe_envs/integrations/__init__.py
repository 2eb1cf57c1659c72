"""Bridges to other libraries, each an optional extra (``fe_envs.integrations.ray``: ``fe-envs[ray]``).

Nothing here is imported by ``import fe_envs``; each module imports its library when it is imported.
"""
