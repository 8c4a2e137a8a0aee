/* List every plugin and device haptix finds: the built-in sim plugin and the plugin files on
 * HAPTIX_PLUGIN_PATH, the executable's folder and the system folders.
 *
 *   cc -std=c99 list_devices.c $(pkg-config --cflags --libs haptix) -o list_devices
 */
#include <stdio.h>
#include <stdlib.h>

#include "haptix.h"

static void fail(const char *what, haptix_status s) {
    char msg[512];
    if (haptix_last_error(msg, sizeof msg, NULL) != HAPTIX_STATUS_OK) msg[0] = '\0';
    fprintf(stderr, "%s: %s (%u): %s\n", what, haptix_status_describe(s), (unsigned)s, msg);
    exit(1);
}

#define TRY(call)                                  \
    do {                                           \
        haptix_status s_ = (call);                 \
        if (s_ != HAPTIX_STATUS_OK) fail(#call, s_); \
    } while (0)

int main(void) {
    haptix_registry *reg = NULL;
    size_t n_plugins = 0, n_refused = 0, p, d;
    printf("haptix %s\n", haptix_version());
    TRY(haptix_registry_new(&reg));
    TRY(haptix_registry_plugin_count(reg, &n_plugins));
    for (p = 0; p < n_plugins; p++) {
        char name[128], version[64], path[1024];
        size_t n_devices = 0;
        TRY(haptix_registry_plugin_name(reg, p, name, sizeof name, NULL));
        TRY(haptix_registry_plugin_version(reg, p, version, sizeof version, NULL));
        TRY(haptix_registry_plugin_path(reg, p, path, sizeof path, NULL));
        printf("plugin %s %s (%s)\n", name, version, path[0] ? path : "built-in");
        TRY(haptix_registry_device_count(reg, p, &n_devices));
        for (d = 0; d < n_devices; d++) {
            char id[128], dev_name[256];
            uint32_t roles = 0;
            haptix_host_device *dev = NULL;
            haptix_device_info info;
            TRY(haptix_registry_device_id(reg, p, d, id, sizeof id, NULL));
            TRY(haptix_registry_device_name(reg, p, d, dev_name, sizeof dev_name, NULL));
            TRY(haptix_registry_device_roles(reg, p, d, &roles));
            TRY(haptix_registry_open(reg, name, id, NULL, &dev));
            info.struct_size = sizeof info;
            TRY(haptix_device_get_info(dev, &info));
            printf("  device %s \"%s\" roles=%s%s%s max_force=%.3f N vendor=%s serial=%s\n", id,
                   dev_name, (roles & HAPTIX_ROLE_MASTER) ? "master " : "",
                   (roles & HAPTIX_ROLE_SLAVE) ? "slave " : "",
                   (roles & HAPTIX_ROLE_CUTANEOUS) ? "cutaneous " : "", info.limits.max_force,
                   info.vendor, info.serial);
            haptix_device_free(dev);
        }
    }
    TRY(haptix_registry_refused_count(reg, &n_refused));
    for (p = 0; p < n_refused; p++) {
        char why[1024];
        TRY(haptix_registry_refused_message(reg, p, why, sizeof why, NULL));
        printf("refused %s\n", why);
    }
    haptix_registry_free(reg);
    return 0;
}
