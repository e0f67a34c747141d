"""gvfrl: learning to drive through GVF predictions, on TorchRL."""

__version__ = "0.1.0"
