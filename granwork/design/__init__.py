"""Design by gradient: local polish of a material's gate objectives with exact linear gradients, checked and corrected by MD (``polish``)."""
