"""DeepNNCar runtime: the brain (pure components) and the runtime that wires them into actor processes."""

__version__ = "0.1.0"
