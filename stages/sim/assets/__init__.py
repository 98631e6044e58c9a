"""Furniture assets from the Debian package sweethome3d-furniture: fetch (install step only),
catalogue by category with real sizes, creators and licences, and mesh loading."""
