//! Wire layout, iceoryx2 services, supervisor, agent process loop and launcher.
