"""Today's irrigation for a real field: sensor history → EKF → scheduler → advice, kept day by
day in a store (``scmarl advise``; docs/tutorials/your_own_field_daily.md)."""
