"""Fleet tools: the launcher (``fleet run``) and the mission report (``fleet report``)."""
