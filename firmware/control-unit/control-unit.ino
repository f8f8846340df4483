// aerohaptix control unit: board glue for the Adafruit Feather ESP32 (the study's vest) and
// the Adafruit QT Py ESP32-S3 (the toolkit's board), Arduino-ESP32 core.
//
// NOT COMPILED OR RUN IN THIS REPOSITORY: no ESP32 toolchain or board here. The logic
// lives in src/cu_core.c, which the test suite compiles with the host compiler, tests and
// fuzzes under sanitizers (tests/test_firmware_core.py). This file only wires it to the
// radio, the USB serial port and the chain lines. See README.md for what has run where.
//
// Profiles (one per board, chosen from the board you build for, or by -D):
//   AEROHAPTIX_BOARD_FEATHER_ESP32: a drop-in for the study's control unit
//     (VibraForge 84488ab, adafruit_esp32_ble_peripheral.ino): name FEATHER_ESP32, service
//     ...0597, JSON writes, chains on pins 26, 25, 5, 19, 21, 14, 32, 15.
//   AEROHAPTIX_BOARD_QTPY_ESP32S3: the toolkit's control unit (QTPyS3.ino): name
//     "QT Py ESP32-S3", service ...0599, 3-byte slot writes, chains on 18, 17, 9, 8 (A0..A3).
// Both: characteristic f22535de-...-d0ea9ff9e410 (READ + WRITE, as the authors'), and a
// status characteristic (READ + NOTIFY) carrying each refusal, dead-man sweep and boot as
// a 12-byte event (cu_event_pack). Chains at 115200 baud 8E1 with EspSoftwareSerial (as the
// authors'): each write bit-bangs and returns when done, so chains go one after another.
//
// Needs the EspSoftwareSerial library.

#include <Arduino.h>
#include <BLE2902.h>
#include <BLEDevice.h>
#include <BLEServer.h>
#include <BLEUtils.h>
#include <SoftwareSerial.h>

extern "C" {
#include "src/cu_core.h"
}

#if !defined(AEROHAPTIX_BOARD_FEATHER_ESP32) && !defined(AEROHAPTIX_BOARD_QTPY_ESP32S3)
#if defined(ARDUINO_FEATHER_ESP32)
#define AEROHAPTIX_BOARD_FEATHER_ESP32
#elif defined(ARDUINO_ADAFRUIT_QTPY_ESP32S3_NOPSRAM) || defined(ARDUINO_ADAFRUIT_QTPY_ESP32S3_N4R2)
#define AEROHAPTIX_BOARD_QTPY_ESP32S3
#else
#error "define AEROHAPTIX_BOARD_FEATHER_ESP32 or AEROHAPTIX_BOARD_QTPY_ESP32S3"
#endif
#endif

#if defined(AEROHAPTIX_BOARD_FEATHER_ESP32)
#define PROFILE_NAME "FEATHER_ESP32"
#define SERVICE_UUID "f10016f6-542b-460a-ac8b-bbb0b2010597"
static const uint8_t kProtocol = CU_PROTO_JSON;
static const int kChainPin[] = {26, 25, 5, 19, 21, 14, 32, 15};  // chain 0..7 (ids 0..239)
#else
#define PROFILE_NAME "QT Py ESP32-S3"
#define SERVICE_UUID "f10016f6-542b-460a-ac8b-bbb0b2010599"
static const uint8_t kProtocol = CU_PROTO_SLOTS;
static const int kChainPin[] = {18, 17, 9, 8};  // chain 0..3; chains 4..15 are refused
#endif
static const uint8_t kChains = sizeof kChainPin / sizeof kChainPin[0];

#define CHARACTERISTIC_UUID "f22535de-5375-44bd-8ca9-d0ea9ff9e410"
#define STATUS_UUID "560d0724-b260-4552-9c76-f76c0c722a96"  // aerohaptix's own: not in the authors'

#ifndef AEROHAPTIX_WATCHDOG_MS
#define AEROHAPTIX_WATCHDOG_MS 2000  // 0 disables the dead-man timer
#endif
#ifndef AEROHAPTIX_DEVICE_NAME
#define AEROHAPTIX_DEVICE_NAME PROFILE_NAME
#endif

static EspSoftwareSerial::UART chainUart[sizeof kChainPin / sizeof kChainPin[0]];
static cu_state core;
static portMUX_TYPE coreLock = portMUX_INITIALIZER_UNLOCKED;
static volatile bool disconnected = false;
static volatile bool connected = false;
static BLECharacteristic *status = nullptr;
static uint8_t lastEvent[CU_EVENT_SIZE];

static void chainWrite(void *, uint8_t chain, const uint8_t *bytes, size_t n) {
  if (chain < kChains) chainUart[chain].write(bytes, n);  // the core never passes another chain
}

// Called from loop() only (cu_init, cu_poll, cu_disconnect run there).
static void onEvent(void *, const cu_event *ev) {
  cu_event_pack(ev, lastEvent);
  if (status) {
    status->setValue(lastEvent, sizeof lastEvent);
    if (connected) status->notify();
  }
  Serial.printf("aerohaptix event code=%u reason=%u seq=%u index=%u field=%u executed=%u dropped=%u value=%ld\n",
                ev->code, ev->reason, ev->seq, ev->index, ev->field, ev->executed, ev->dropped,
                (long)ev->value);
}

// The radio task and loop() share the receive queue; the core takes this around it.
static void coreLockFn(void *, int take) {
  if (take)
    portENTER_CRITICAL(&coreLock);
  else
    portEXIT_CRITICAL(&coreLock);
}

class Callbacks : public BLECharacteristicCallbacks {
  void onWrite(BLECharacteristic *c) override {
    // Queued (or refused with an event); executed by loop(), never here.
    cu_ble_receive(&core, c->getData(), c->getLength());
  }
};

class ServerCallbacks : public BLEServerCallbacks {
  void onConnect(BLEServer *) override { connected = true; }
  void onDisconnect(BLEServer *) override {
    connected = false;
    disconnected = true;  // handled in loop(): sweep every chain, then advertise again
  }
};

void setup() {
  Serial.begin(115200);  // USB: the serial control-unit input (slots) and the event log
  for (uint8_t c = 0; c < kChains; ++c) {
    chainUart[c].begin(115200, SWSERIAL_8E1, -1, kChainPin[c], false);
    chainUart[c].enableIntTx(false);
  }
  cu_config cfg;
  cu_default_config(&cfg);
  cfg.watchdog_ms = AEROHAPTIX_WATCHDOG_MS;
  cfg.protocol = kProtocol;
  cfg.chain_count = kChains;
  cu_hooks hooks = {chainWrite, onEvent, coreLockFn, nullptr};
  // Boot sweep: every address on every chain stopped, before the radio starts.
  cu_init(&core, &cfg, &hooks, millis());

  BLEDevice::init(AEROHAPTIX_DEVICE_NAME);
  BLEDevice::setMTU(517);  // 7 JSON objects fit one ATT write; the central may ask less
  BLEServer *server = BLEDevice::createServer();
  server->setCallbacks(new ServerCallbacks());
  BLEService *service = server->createService(SERVICE_UUID);
  BLECharacteristic *ch = service->createCharacteristic(
      CHARACTERISTIC_UUID, BLECharacteristic::PROPERTY_READ | BLECharacteristic::PROPERTY_WRITE);
  ch->setValue("0");
  ch->setCallbacks(new Callbacks());
  status = service->createCharacteristic(
      STATUS_UUID, BLECharacteristic::PROPERTY_READ | BLECharacteristic::PROPERTY_NOTIFY);
  status->addDescriptor(new BLE2902());
  status->setValue(lastEvent, sizeof lastEvent);  // the boot event until something happens
  service->start();
  BLEAdvertising *adv = BLEDevice::getAdvertising();
  adv->addServiceUUID(SERVICE_UUID);
  adv->setScanResponse(true);
  BLEDevice::startAdvertising();
}

void loop() {
  uint8_t sbuf[64];
  int avail = Serial.available();
  while (avail > 0) {
    int got = Serial.readBytes(sbuf, avail < (int)sizeof sbuf ? avail : (int)sizeof sbuf);
    if (got <= 0) break;
    cu_serial_input(&core, sbuf, (size_t)got, millis());
    avail -= got;
  }
  if (disconnected) {
    disconnected = false;
    cu_disconnect(&core, millis());
    delay(100);
    BLEDevice::startAdvertising();
  }
  cu_poll(&core, millis());  // queued writes, serial batch end, dead-man timer
}
