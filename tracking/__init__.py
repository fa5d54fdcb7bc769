"""filwind tracking: filament centreline and vane pose from high-speed footage."""

__all__: list[str] = []
