"""The 10 kHz firmware core of the active seat belt (numpy + standard library only).

Modules: ``config`` (design file schema and loader), ``observer``, ``controller``, ``state_machine``,
``timing``, ``core`` (the :class:`rt.core.Core` lifecycle and real-time step), ``codec`` and ``e2e``
(frames). Nothing is imported here, so ``import rt.config`` stays cheap for ``sim``.
"""
