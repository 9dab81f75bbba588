qwm_add_library(qwm_search TORCH DEPS qwm_models fmt::fmt)
