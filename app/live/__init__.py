"""Live pipelines that run in the source's reader thread and annotate every Frame's metadata
(``laser_processor``: stripe -> profile -> scan points for laser-line sources)."""
