"""The FreeMotion command line and, later, the torch-free inference service."""
