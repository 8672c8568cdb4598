"""FreeMotion model package. Importing it never imports torch: the geometry modules are numpy only."""
