"""filwind simulator: 3D ANCF filament with axial transport, contact and integrators."""

__all__: list[str] = []
