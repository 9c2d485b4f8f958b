"""Qt-free models behind MemoryTalker Studio: jobs (runners, latest-job-wins), clock,
transport, session, comparison, slot inspection, speaker map."""
