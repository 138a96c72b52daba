"""PDF acceptance reports and deviation maps, built from a finished run folder alone."""
