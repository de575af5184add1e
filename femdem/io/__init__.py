"""Output: ParaView files, histories, progress bars."""
