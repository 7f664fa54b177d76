"""The SQLite store (:mod:`.store`: demonstrations, DMPs, episodes, training runs) and how a
trial's record is saved into it and regenerated from it (:mod:`.persistence`)."""
