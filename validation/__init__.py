"""filwind validation: alignment, reversing gap, agreement scores, V&V report."""

__all__: list[str] = []
