"""The console's screens: main (panels and hand controller), help, threshold edit and confirmation."""
